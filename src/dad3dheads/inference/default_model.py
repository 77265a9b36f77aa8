"""The models shipped inside the package, by name.

* ``default`` (``data/mobile_real.pt``): the ``mobile`` preset (MobileNetV2 at
  128 px, the open head model) trained on synthetic portraits (``dad3d
  synth``) AND real photos: 300-W's with their 68 human landmarks and AFLW's
  at every yaw with up to 21 landmarks and a yaw label (2D-only
  supervision). Both sets' annotations and photos are for research and
  non-commercial use only, and a model trained on them carries those terms.
* ``synthetic`` (``data/mobile_synth.pt``): the same preset trained on
  synthetic data only, free of those terms (and far less accurate on real
  photos).
* ``fast`` (``data/mobile_real96.pt``): ``default`` carried to 96 px crops
  (its pooling grid folded exactly, :mod:`dad3dheads.model.resize`) and
  fine-tuned there on the same data: the network of ``dad3d predict --fast``,
  about half the network time per face. Same terms as ``default``.

``docs/results.md`` gives the exact commands and the scores of both. A file
holds the network weights and the resolved config; the head-model layer is
rebuilt from the shipped head model, whose content hash must match.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import InputError

__all__ = [
    "DEFAULT_MODEL_LABEL",
    "FAST_MODEL",
    "FAST_MODEL_LABEL",
    "MODELS",
    "SYNTHETIC_MODEL_LABEL",
    "default_checkpoint",
    "model_checkpoint",
    "resolve_checkpoint",
]

DEFAULT_MODEL_LABEL = (
    "mobile preset, trained on synthetic portraits (dad3d synth), the 300-W real photos "
    "(68 landmarks) and the AFLW real photos at every yaw (up to 21 landmarks and a yaw "
    "label), 2D supervision; carries 300-W's and AFLW's terms: research and non-commercial "
    "use only"
)
SYNTHETIC_MODEL_LABEL = "mobile preset, trained on synthetic data only (dad3d synth)"
FAST_MODEL_LABEL = (
    "mobile preset at 96 px (the fast path's network): fine-tuned at 96 px on synthetic "
    "portraits, the 300-W real photos and the AFLW real photos at every yaw; carries 300-W's "
    "and AFLW's terms: research and non-commercial use only"
)
#: name -> (file in inference/data, label)
MODELS = {
    "default": ("mobile_real.pt", DEFAULT_MODEL_LABEL),
    "synthetic": ("mobile_synth.pt", SYNTHETIC_MODEL_LABEL),
    "fast": ("mobile_real96.pt", FAST_MODEL_LABEL),
}
#: the shipped model ``--fast`` runs when no checkpoint is given
FAST_MODEL = "fast"


def model_checkpoint(name: str) -> Path:
    """Path of the shipped model ``name`` (:data:`MODELS`), or a clear error."""
    if name not in MODELS:
        raise InputError(f"no shipped model {name!r}; shipped: {', '.join(MODELS)}")
    path = Path(str(resources.files("dad3dheads.inference") / "data" / MODELS[name][0]))
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: the shipped model {name!r} is missing from this install; "
            "give --checkpoint CKPT (a dad3d train checkpoint)"
        )
    return path


def default_checkpoint() -> Path:
    """Path of the shipped default model."""
    return model_checkpoint("default")


def resolve_checkpoint(spec: str | Path | None) -> Path:
    """``None`` -> the default model; a shipped model's name (``synthetic``) -> its file;
    anything else is a path."""
    if spec is None:
        return default_checkpoint()
    if isinstance(spec, str) and spec in MODELS:
        return model_checkpoint(spec)
    return Path(spec)
