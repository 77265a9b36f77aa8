"""The default model shipped inside the package.

``data/mobile_synth.pt`` is the ``mobile`` preset (MobileNetV2 at 128 px, the
open head model) trained ON SYNTHETIC DATA ONLY (``dad3d synth``) on a 2-core
CPU; ``docs/results.md`` gives the exact commands and its scores. It is a
working baseline for the toolkit's commands, not a model for real-world use.
The file holds the network weights and the resolved config; the head-model
layer is rebuilt from the shipped head model, whose content hash must match.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["DEFAULT_MODEL_LABEL", "default_checkpoint"]

DEFAULT_MODEL_FILE = "mobile_synth.pt"
DEFAULT_MODEL_LABEL = "mobile preset, trained on synthetic data only (dad3d synth)"


def default_checkpoint() -> Path:
    """Path of the shipped default model, or a clear error if the install lacks it."""
    path = Path(str(resources.files("dad3dheads.inference") / "data" / DEFAULT_MODEL_FILE))
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: the shipped default model is missing from this install; "
            "give --checkpoint CKPT (a dad3d train checkpoint)"
        )
    return path
