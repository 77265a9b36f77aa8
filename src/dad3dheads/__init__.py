"""dad3dheads: 3D head alignment from a single image (DAD-3DHeads, CVPR 2022).

>>> from dad3dheads import Predictor
>>> heads = Predictor.load()("photo.jpg")   # dad3d predict's model and settings
>>> heads[0].landmarks_68                   # (68, 2) image pixels

``import dad3dheads`` loads no numpy or torch: the names below are imported from
:mod:`dad3dheads.inference` when first used.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

try:
    __version__ = version("dad3dheads")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

if TYPE_CHECKING:  # for type checkers only; at run time __getattr__ imports them
    from .inference.detector import Detection, FaceDetector
    from .inference.predictor import HeadPrediction, ImagePrediction, Predictor

#: the public API the package's root offers: name -> the module that defines it. Never
#: imported by the package itself (docs/architecture.md: the root is layer 0)
_LAZY = {
    "Predictor": "dad3dheads.inference.predictor",
    "HeadPrediction": "dad3dheads.inference.predictor",
    "ImagePrediction": "dad3dheads.inference.predictor",
    "Detection": "dad3dheads.inference.detector",
    "FaceDetector": "dad3dheads.inference.detector",
}

__all__ = [
    "Detection",
    "FaceDetector",
    "HeadPrediction",
    "ImagePrediction",
    "Predictor",
    "__version__",
]


def __getattr__(name: str) -> Any:
    """``dad3dheads.Predictor`` and the other names of :data:`_LAZY`, imported on first use."""
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dad3dheads' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
