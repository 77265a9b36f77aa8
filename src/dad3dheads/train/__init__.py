"""DAD-3DNet training on PyTorch Lightning 2: configs, the module, ``fit``."""

import logging

from ..extras import require

require("train", "dad3dheads.train")

from .config import ExperimentConfig, load_config
from .datamodule import DAD3DDataModule
from .fit import fit
from .module import DAD3DLightning

__all__ = ["DAD3DDataModule", "DAD3DLightning", "ExperimentConfig", "fit", "load_config"]


def _follow_application_logging() -> None:
    """Lightning sets its loggers to INFO and adds its own handler when it is imported
    ("GPU available: ...", printed twice beside the application's handler). Where the
    application has configured logging (``dad3d``: warnings only unless ``-v``), its
    level and handlers rule instead."""
    if not logging.getLogger().handlers:
        return
    for name in ("lightning", "lightning.pytorch", "lightning.fabric"):
        lg = logging.getLogger(name)
        lg.setLevel(logging.NOTSET)
        for h in list(lg.handlers):
            lg.removeHandler(h)
        lg.propagate = True


_follow_application_logging()
