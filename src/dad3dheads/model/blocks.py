"""DAD-3DNet's building blocks (:mod:`dad3dheads.model.dad3dnet` puts them together).

The depthwise-separable conv block and the BiFPN repeat; the encoder, a timm
model with ``features_only`` (channels read from ``feature_info``), and its split
into the modules up to stage 3 (strides 4, 8, 16, which feed the BiFPN) and the
rest; the regression head's form and the reduction before a grid pooling.
"""

from __future__ import annotations

from typing import Any, cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import InputError

__all__ = [
    "BiFPNBlock",
    "create_backbone",
    "grid_reduce",
    "load_encoder_state",
    "regression_head",
    "split_backbone",
]


class _ConvBNAct(nn.Sequential):
    def __init__(self, cin: int, cout: int, k: int = 3, stride: int = 1) -> None:
        super().__init__(
            nn.Conv2d(cin, cin, k, stride, k // 2, groups=cin, bias=False),
            nn.Conv2d(cin, cout, 1, bias=False),
            nn.BatchNorm2d(cout),
            nn.SiLU(inplace=True),
        )


class BiFPNBlock(nn.Module):
    """One BiFPN repeat (top-down then bottom-up, fast normalised fusion).

    ``outputs`` levels come out of the bottom-up path (the last block only
    builds the levels that are used, so every weight gets a gradient).
    """

    def __init__(self, channels: int, levels: int, outputs: int | None = None) -> None:
        super().__init__()
        self.levels = levels
        self.outputs = levels if outputs is None else outputs
        self.td = nn.ModuleList(_ConvBNAct(channels, channels) for _ in range(levels - 1))
        self.bu = nn.ModuleList(_ConvBNAct(channels, channels) for _ in range(self.outputs - 1))
        self.w_td = nn.Parameter(torch.ones(levels - 1, 2))
        self.w_bu = nn.Parameter(torch.ones(max(self.outputs - 1, 1), 3))

    @staticmethod
    def _fuse(weights: Tensor, inputs: list[Tensor]) -> Tensor:
        w = F.relu(weights)
        w = w / (w.sum() + 1e-4)
        out = w[0] * inputs[0]
        for wi, x in zip(w[1:], inputs[1:], strict=True):
            out = out + wi * x
        return out

    def forward(self, feats: list[Tensor]) -> list[Tensor]:
        L = self.levels
        td = [feats[-1]]
        for i in range(L - 2, -1, -1):  # top-down, finest level last
            up = F.interpolate(td[-1], size=feats[i].shape[-2:], mode="nearest")
            td.append(self.td[i](self._fuse(self.w_td[i], [feats[i], up])))
        td = td[::-1]  # index by level again
        out = [td[0]]
        for i in range(1, self.outputs):  # bottom-up
            down = F.adaptive_max_pool2d(out[-1], td[i].shape[-2:])
            mid = td[i] if i < L - 1 else feats[i]
            out.append(self.bu[i - 1](self._fuse(self.w_bu[i - 1], [feats[i], mid, down])))
        return out


def load_encoder_state(model: nn.Module, state: dict[str, Tensor], encoder: str) -> None:
    """Load ``state`` into ``model``: every tensor must fit, most of the model be covered."""
    own = model.state_dict()
    bad = [k for k, v in state.items() if k in own and own[k].shape != v.shape]
    unknown = [k for k in state if k not in own]
    covered = sum(1 for k in own if k in state)
    if bad or covered < len(own) // 2:
        raise InputError(
            f"the pretrained state does not fit {encoder}: {len(bad)} tensors of another shape "
            f"(e.g. {bad[:2]}), {covered}/{len(own)} of the model's tensors covered"
        )
    model.load_state_dict({k: v for k, v in state.items() if k not in unknown}, strict=False)


def create_backbone(
    encoder: str, pretrained_state: dict[str, Tensor] | None
) -> tuple[nn.ModuleDict, bool]:
    """The timm model ``encoder`` as a feature extractor of its stages 1-4 (strides 4, 8,
    16, 32), with ``pretrained_state`` loaded when given, and whether its module names
    are flattened (a model without a keyed feature wrapper, rebuilt as a module list)."""
    import timm

    # ResNets: no zero-initialised last BN per block, so that every weight
    # trains from the first step (and gets a gradient in the model tests)
    extra: dict[str, Any] = (
        {"zero_init_last": False} if encoder.startswith(("resnet", "resnext")) else {}
    )
    features = timm.create_model(
        encoder, pretrained=False, features_only=True, out_indices=(1, 2, 3, 4), **extra
    )
    if hasattr(features, "keys"):
        # timm's feature wrappers with keys (FeatureListNet, FeatureDictNet, ...) are
        # ModuleDicts; create_model is typed as returning any nn.Module
        backbone = cast(nn.ModuleDict, features)
        if pretrained_state is not None:
            load_encoder_state(backbone, pretrained_state, encoder)
        return backbone, False
    # e.g. EfficientNetFeatures: rebuild as a module list
    from timm.models import FeatureListNet

    full = timm.create_model(encoder, pretrained=False)
    if pretrained_state is not None:
        load_encoder_state(full, pretrained_state, encoder)
    return FeatureListNet(full, out_indices=(1, 2, 3, 4), flatten_sequential=True), True


def split_backbone(
    backbone: nn.ModuleDict, flattened: bool
) -> tuple[list[int], list[nn.Module], list[nn.Module], list[int]]:
    """``backbone``'s stage channels (strides 4, 8, 16, 32), its modules up to stage 3,
    the rest (stage 4), and the indices of the modules among the first whose outputs are
    stages 1-3 (the BiFPN's inputs)."""
    from timm.models import FeatureInfo

    # timm's FeatureInfo (nn.Module's attribute typing says Tensor | Module)
    info = cast(FeatureInfo, backbone.feature_info)
    channels = info.channels()
    names = list(backbone.keys())

    def key(module_name: str) -> str:
        return module_name.replace(".", "_") if flattened else module_name.split(".")[0]

    taps = [names.index(key(m)) for m in info.module_name()[:3]]
    cut = taps[-1] + 1
    modules = dict(backbone.items())
    return channels, [modules[n] for n in names[:cut]], [modules[n] for n in names[cut:]], taps


def regression_head(cin: int, cout: int, dropout: float) -> nn.Sequential:
    """A regression head: Linear-512, ReLU, Dropout, Linear (the release's form)."""
    return nn.Sequential(
        nn.Linear(cin, 512), nn.ReLU(inplace=True), nn.Dropout(dropout), nn.Linear(512, cout)
    )


def grid_reduce(cin: int, cout: int) -> nn.Sequential:
    """The 1x1 conv + BN + ReLU before a grid pooling (``pool_grid`` > 1)."""
    return nn.Sequential(nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(True))
