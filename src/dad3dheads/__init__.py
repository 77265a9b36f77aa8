"""dad3dheads: 3D head alignment from a single image (DAD-3DHeads, CVPR 2022)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dad3dheads")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
