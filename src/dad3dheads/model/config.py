"""The network's configuration (the ``model`` section of an experiment config).

Training reads it from the YAML file (:mod:`dad3dheads.train.config`, which
checks every value's type and range); a checkpoint carries it, and
:mod:`dad3dheads.model.checkpoint` rebuilds the network from it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from ..errors import InputError

__all__ = ["ModelConfig", "model_config_from_dict"]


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
    # > 0: a 1x1 conv to this many channels before the pooling (1280: MobileNetV2's
    # own ImageNet head conv); 0: the release's pooling of the last stage
    head_channels: int = 0
    head_dropout: float = 0.3  # before each regression head's last linear layer (the release's)
    # 1: the heads see the last stage's mean over the crop (the release); g > 1: a
    # 1x1 conv to 64 channels, then the mean over each cell of a g x g grid, flattened
    pool_grid: int = 1
    # true: the 6D rotation comes from a regression head of its own instead of the
    # shared parameter head (model/dad3dnet.py)
    rotation_head: bool = False
    # c > 0 (with rotation_head and pool_grid > 1): the rotation head sees its own
    # c-channel reduction of the last stage, not the 64 channels the heads share;
    # 128 trailed the mobile preset by 13 % in pose error after 3 epochs
    # (docs/experiments.md, run 22)
    rotation_channels: int = 0
    # true: the encoder's batch norms are folded into its convolutions once its
    # (pretrained) weights are loaded, and it trains without normalisation
    # (model/fold.py): a 1.37x faster step, but with frozen ImageNet statistics the
    # mobile preset learned far more slowly per step (docs/experiments.md, run 15)
    fold_encoder_bn: bool = False
    # k > 0: the encoder's modules up to its k-th feature stage (1: stride 4,
    # 2: stride 8, ...) keep their (ImageNet) weights: no gradient flows into them,
    # so their backward pass is skipped; their batch norms still normalise with
    # batch statistics and update their running ones (model/dad3dnet.py). A faster
    # step, but within the hour neither 1 nor 2 beat the mobile preset without it
    # (docs/experiments.md, runs 17 and 18)
    freeze_encoder_stages: int = 0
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


def model_config_from_dict(raw: Any, where: str) -> ModelConfig:
    """The :class:`ModelConfig` a checkpoint saved; an ``InputError`` naming ``where`` for
    a key this version does not know or a value of the wrong kind."""
    if not isinstance(raw, dict):
        raise InputError(f"{where}: the model config must be a mapping, got {type(raw).__name__}")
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
