"""The network's configuration (the ``model`` section of an experiment config).

Training reads it from the YAML file (:mod:`dad3dheads.train.config`, which
checks every value's type and range); a checkpoint carries it, and
:mod:`dad3dheads.model.checkpoint` rebuilds the network from it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..errors import InputError

__all__ = ["REMOVED", "ModelConfig", "drop_removed", "model_config_from_dict"]


@dataclass(frozen=True)
class ModelConfig:
    encoder: str = "mobilenetv2_100"
    image_size: int = 128
    feature_size: int = 64
    bifpn_blocks: int = 1
    head_model: str = "open"
    assets: str | None = None
    # the head model's identity / expression components the network predicts; None: all
    # of them (the open model's 120 / 52, FLAME 2020's 300 / 100)
    num_shape: int | None = None
    num_expression: int | None = None
    pretrained: str = "none"  # "imagenet" (mobilenetv2_100), or a state dict path
    # "camera": the network's rotation is the camera-frame rotation (the paper);
    # "view": it is relative to the viewing ray, plus a focal-length head, and
    # R_camera = R_ray @ R_view (geometry/view.py)
    rotation_frame: str = "camera"
    heatmap_prior: float | None = None  # initial heatmap probability (None: default init)
    head_dropout: float = 0.3  # before each regression head's last linear layer (the release's)
    # 1: the heads see the last stage's mean over the crop (the release); g > 1: a
    # 1x1 conv to 64 channels, then the mean over each cell of a g x g grid, flattened
    pool_grid: int = 1
    # true: the 6D rotation comes from a regression head of its own instead of the
    # shared parameter head (model/dad3dnet.py)
    rotation_head: bool = False
    # true (rotation_frame view only): a head for the anchor's offset from the
    # weak-perspective translation, trained by loss.anchor; the viewing ray runs
    # through that anchor instead of the translation (model/dad3dnet.py)
    anchor_head: bool = False
    # a dad3d checkpoint (a dad3d train checkpoint or a slim export such as the
    # shipped model) whose network weights, its moving average when it kept one,
    # start this run instead of model.pretrained; the optimiser, schedule and
    # clock start fresh, and the network must be the same (fine-tuning)
    init_from: str | None = None
    # true: the network's shape / expression / jaw outputs are clamped into the head
    # model's valid ranges (headmodel/bounds.py), so no image makes a head the model
    # was not meant to make; loss.bounds keeps the raw outputs near the range
    bound_coefficients: bool = True


#: settings removed in dad3dheads 0.2 (issue 25, "prune what lost"), each with the
#: value that meant off: trained and documented as not helping (docs/experiments.md:
#: head_channels run 8 F, fold_encoder_bn run 15, freeze_encoder_stages runs 17 and
#: 18, rotation_channels run 22), used by no preset and no shipped model. An old
#: checkpoint or config that holds one at its off value still loads (the key is
#: dropped); any other value is refused (:func:`drop_removed`).
REMOVED: dict[str, Any] = {
    "head_channels": 0,
    "fold_encoder_bn": False,
    "freeze_encoder_stages": 0,
    "rotation_channels": 0,
}


def drop_removed(
    section: str, values: dict[str, Any], removed: dict[str, Any], origin: Callable[[str], str]
) -> dict[str, Any]:
    """``values`` without the keys of ``removed`` that hold their off value; an
    ``InputError`` (from ``origin(section.key)``) for one that holds anything else."""
    out = dict(values)
    for key, off in removed.items():
        if key not in out:
            continue
        value = out.pop(key)
        if not (value == off and isinstance(value, bool) == isinstance(off, bool)):
            raise InputError(
                f"{origin(f'{section}.{key}')}: {section}.{key} was removed in dad3dheads 0.2 "
                f"(it did not help: docs/experiments.md); this checkpoint/config uses "
                f"{key}={value!r}"
            )
    return out


def model_config_from_dict(raw: Any, where: str) -> ModelConfig:
    """The :class:`ModelConfig` a checkpoint saved; an ``InputError`` naming ``where`` for
    a key this version does not know or a value of the wrong kind (a removed key, see
    :data:`REMOVED`, is dropped when it holds its off value)."""
    if not isinstance(raw, dict):
        raise InputError(f"{where}: the model config must be a mapping, got {type(raw).__name__}")
    raw = drop_removed("model", raw, REMOVED, lambda key: where)
    fields = {f.name: f for f in dataclasses.fields(ModelConfig)}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise InputError(f"{where}: unknown model settings {unknown} (a newer dad3dheads?)")
    defaults = ModelConfig()
    for key, value in raw.items():
        default = getattr(defaults, key)
        kinds: tuple[type, ...] = (type(default),) if default is not None else (str, float, int)
        if isinstance(default, float):
            kinds = (float, int)
        ok = value is None or (
            isinstance(value, kinds)
            and not (isinstance(value, bool) and not isinstance(default, bool))
        )
        if not ok:
            raise InputError(f"{where}: model.{key} = {value!r} is not a {kinds[0].__name__}")
    return ModelConfig(**raw)
