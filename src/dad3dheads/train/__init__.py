"""DAD-3DNet training on PyTorch Lightning 2: configs, the module, ``fit``."""

from .config import ExperimentConfig, load_config
from .fit import fit
from .module import DAD3DDataModule, DAD3DLightning

__all__ = ["DAD3DDataModule", "DAD3DLightning", "ExperimentConfig", "fit", "load_config"]
