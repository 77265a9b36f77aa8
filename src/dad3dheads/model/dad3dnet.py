"""DAD-3DNet: encoder, BiFPN landmark heatmaps, fusion, regression heads, head-model decoder.

As released (``docs/conventions.md`` §12), with the encoder
generic (any timm model with ``features_only``; channels read from
``feature_info``):

* encoder stages 1-3 (strides 4, 8, 16) feed a BiFPN over five levels (the
  three stages and two down-sampled extra levels), ``feature_size`` channels,
  ``bifpn_blocks`` repeats;
* 68 landmark heatmaps from the stride-4 BiFPN level;
* fusion: heatmaps resized to the stride-16 size through a sigmoid,
  concatenated with the stage-3 features and the stride-16 BiFPN level, a 1x1
  conv back to the stage-3 width, multiplied with the stage-3 features, then
  the encoder's remaining stage (stage 4);
* heads (avg-pool, Linear-512, ReLU, Dropout 0.3, Linear): the parameter
  vector (:class:`~dad3dheads.model.spec.ParameterSpec`) and 68 2D landmarks
  in [0, 1] of the crop;
* decoding by the head-model layer: ``posed = R (v + [0, 0, 0.05])``, crop
  pixels by the weak-perspective camera (``docs/conventions.md`` §4).

Options that are not in the release (all off by default):

* ``predict_focal``: one more head of the same form, the log focal length in
  crop units (``log(f * crop_scale / S)``), which the perspective of a head
  reveals; with it the rotation can be predicted in the viewing ray's frame
  and turned into the camera frame (:mod:`dad3dheads.geometry.view`);
* ``anchor_head``: one more head, the offset of the head's anchor (the image
  of the rotation centre, through which the viewing ray runs) from the
  weak-perspective translation. The translation fits the projected mesh, not
  the anchor: for v18 it missed the anchor by 2.8 crop pixels on average,
  which cost 4 % of its pose error (docs/experiments.md);
* ``heatmap_prior``: the heatmap logits' bias starts at ``logit(prior)``
  (RetinaNet's prior initialisation). From the default 0 every heatmap is 0.5
  everywhere, the soft IoU is about 0.05 and barely moves, and on 2 CPU cores
  the heatmap loss stayed flat for ~5 epochs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import InputError
from ..geometry.projection import MESH_OFFSET, weak_perspective_to_crop
from ..geometry.rotations import rotation_6d_to_matrix
from ..headmodel.layer import HeadModelLayer
from .spec import HeadParams, ParameterSpec

__all__ = ["MESH_OFFSET", "DAD3DNet", "DAD3DNetOutput", "decode", "pose", "pose_to_crop"]


@dataclass
class DAD3DNetOutput:
    """Network outputs. Shapes: ``params (B, P)``, ``landmarks (B, 68, 2)`` in [0, 1],
    ``heatmaps (B, 68, S/4, S/4)`` (logits), ``log_focal (B, 1)`` or ``None``,
    ``anchor (B, 2)`` or ``None``: the head's anchor (the image of the rotation
    centre) minus the weak-perspective translation, in the translation's units.
    With coefficient bounds (:meth:`DAD3DNet.set_coefficient_bounds`) ``params``
    has its shape / expression / jaw entries clamped into them and
    ``params_raw`` is the heads' output before the clamp (for the penalty that
    keeps it near the range); otherwise ``params_raw`` is ``None``."""

    params: Tensor
    landmarks: Tensor
    heatmaps: Tensor
    log_focal: Tensor | None = None
    anchor: Tensor | None = None
    params_raw: Tensor | None = None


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
        return sum(wi * x for wi, x in zip(w, inputs, strict=True))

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


def _load_encoder_state(model: nn.Module, state: dict[str, Tensor], encoder: str) -> None:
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


def _head(cin: int, cout: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(cin, 512), nn.ReLU(inplace=True), nn.Dropout(dropout), nn.Linear(512, cout)
    )


def _grid_reduce(cin: int, cout: int) -> nn.Sequential:
    """The 1x1 conv + BN + ReLU before a grid pooling (``pool_grid`` > 1)."""
    return nn.Sequential(nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(True))


#: channels of the 1x1 reduction before a spatial grid pooling (``pool_grid`` > 1)
POOL_GRID_CHANNELS = 64


class DAD3DNet(nn.Module):
    """The network (see the module docstring).

    Args:
        spec: the parameter vector layout (from the head model).
        encoder: a timm model name (``resnet50`` for the paper preset,
            ``mobilenetv2_100`` for the mobile one).
        feature_size, bifpn_blocks: BiFPN width and repeats (256 / 2 in the paper).
        num_landmarks: 68.
        pretrained_state: an optional encoder state dict (e.g. ImageNet weights).
        predict_focal: add the focal-length head (module docstring).
        heatmap_prior: initial heatmap probability (``None``: PyTorch's default init).
        head_dropout: dropout before the last linear layer of each regression head
            (0.3, the release's).
        pool_grid: 1: the heads see the mean of the last stage over the image (the
            release). g > 1: a 1x1 conv to :data:`POOL_GRID_CHANNELS` channels, a mean
            over each cell of a g x g grid, flattened, so that the heads see where
            in the crop each feature is (at 128 px and g = 4 the grid is the stage's
            own 4 x 4 map).
        rotation_head: the 6D rotation from a head of its own (same form), not from
            the shared parameter head, whose hidden layer then serves shape,
            expression, jaw, translation and scale only; the packed ``params``
            are the same either way.
    """

    def __init__(
        self,
        spec: ParameterSpec,
        encoder: str = "resnet50",
        *,
        feature_size: int = 256,
        bifpn_blocks: int = 2,
        num_landmarks: int = 68,
        pretrained_state: dict[str, Tensor] | None = None,
        predict_focal: bool = False,
        heatmap_prior: float | None = None,
        head_dropout: float = 0.3,
        pool_grid: int = 1,
        rotation_head: bool = False,
        anchor_head: bool = False,
    ) -> None:
        super().__init__()
        import timm
        from timm.models import FeatureInfo

        self.spec = spec
        self.num_landmarks = num_landmarks
        self.register_buffer("coef_low", None, persistent=False)
        self.register_buffer("coef_high", None, persistent=False)
        # ResNets: no zero-initialised last BN per block, so that every weight
        # trains from the first step (and gets a gradient in the model tests)
        extra: dict[str, Any] = (
            {"zero_init_last": False} if encoder.startswith(("resnet", "resnext")) else {}
        )
        features = timm.create_model(
            encoder, pretrained=False, features_only=True, out_indices=(1, 2, 3, 4), **extra
        )
        flattened = False
        backbone: nn.ModuleDict
        if hasattr(features, "keys"):
            # timm's feature wrappers with keys (FeatureListNet, FeatureDictNet, ...) are
            # ModuleDicts; create_model is typed as returning any nn.Module
            backbone = cast(nn.ModuleDict, features)
            if pretrained_state is not None:
                _load_encoder_state(backbone, pretrained_state, encoder)
        else:  # e.g. EfficientNetFeatures: rebuild as a module list
            from timm.models import FeatureListNet

            full = timm.create_model(encoder, pretrained=False)
            if pretrained_state is not None:
                _load_encoder_state(full, pretrained_state, encoder)
            backbone = FeatureListNet(full, out_indices=(1, 2, 3, 4), flatten_sequential=True)
            flattened = True
        # timm's FeatureInfo (nn.Module's attribute typing says Tensor | Module)
        info = cast(FeatureInfo, backbone.feature_info)
        self.channels = info.channels()  # strides 4, 8, 16, 32
        # split the backbone: modules up to stage 3, then the rest (stage 4)
        names = list(backbone.keys())

        def key(module_name: str) -> str:
            return module_name.replace(".", "_") if flattened else module_name.split(".")[0]

        taps = [names.index(key(m)) for m in info.module_name()[:3]]
        cut = taps[-1] + 1
        modules = dict(backbone.items())
        self.stem = nn.ModuleList(modules[n] for n in names[:cut])
        self.tail = nn.ModuleList(modules[n] for n in names[cut:])
        self._taps = set(taps)
        c1, c2, c3, c4 = self.channels
        self.lateral = nn.ModuleList(nn.Conv2d(c, feature_size, 1) for c in (c1, c2, c3))
        self.extra = nn.ModuleList(
            [_ConvBNAct(feature_size, feature_size, stride=2) for _ in range(2)]
        )
        # the heads use the stride-4 and stride-16 levels: the last block stops there
        self.bifpn = nn.Sequential(
            *[
                BiFPNBlock(feature_size, 5, outputs=5 if k < bifpn_blocks - 1 else 3)
                for k in range(bifpn_blocks)
            ]
        )
        self.heatmap_head = nn.Sequential(
            _ConvBNAct(feature_size, feature_size), nn.Conv2d(feature_size, num_landmarks, 1)
        )
        self.fusion = nn.Conv2d(c3 + feature_size + num_landmarks, c3, 1)
        pooled = c4
        if pool_grid < 1:
            raise InputError(f"pool_grid must be >= 1, got {pool_grid}")
        self.pool_grid = pool_grid
        self.pool_reduce: nn.Sequential | None = None
        if pool_grid > 1:
            self.pool_reduce = _grid_reduce(pooled, POOL_GRID_CHANNELS)
            pooled = POOL_GRID_CHANNELS * pool_grid * pool_grid
        self.rotation_slice: slice | None = None
        self.rotation_head: nn.Sequential | None = None
        if rotation_head:
            self.rotation_slice = spec.slices()["rotation"]
            width = self.rotation_slice.stop - self.rotation_slice.start
            self.rotation_head = _head(pooled, width, head_dropout)
            self.params_head = _head(pooled, spec.size - width, head_dropout)
        else:
            self.params_head = _head(pooled, spec.size, head_dropout)
        self.landmarks_head = _head(pooled, 2 * num_landmarks, head_dropout)
        self.focal_head = _head(pooled, 1, head_dropout) if predict_focal else None
        self.anchor_head = _head(pooled, 2, head_dropout) if anchor_head else None
        if heatmap_prior is not None:
            if not 0.0 < heatmap_prior < 1.0:
                raise InputError(f"heatmap_prior must be in (0, 1), got {heatmap_prior}")
            logits = self.heatmap_head[-1]
            assert isinstance(logits, nn.Conv2d) and logits.bias is not None
            nn.init.constant_(logits.bias, math.log(heatmap_prior / (1.0 - heatmap_prior)))

    coef_low: Tensor | None
    coef_high: Tensor | None

    def set_coefficient_bounds(self, low: Tensor | None, high: Tensor | None) -> None:
        """Clamp the packed ``shape | expression | jaw`` entries of ``params`` into
        ``[low, high]`` (``(S + E + 3,)`` each, e.g. from
        :func:`~dad3dheads.headmodel.coefficient_bounds`), so that no input can make the
        head model leave its valid range; ``None`` removes the bounds. The bounds are
        buffers outside the state dict (they follow from the head model)."""
        if low is None or high is None:
            self.coef_low = self.coef_high = None
            return
        sl = self.spec.slices()
        width = sl["jaw"].stop
        if (
            sl["shape"].start != 0
            or sl["expression"].start != sl["shape"].stop
            or (sl["jaw"].start != sl["expression"].stop)
        ):
            raise InputError("coefficient bounds need shape | expression | jaw first in the spec")
        if low.shape != (width,) or high.shape != (width,) or bool((low > high).any()):
            raise InputError(f"bounds must be ({width},) each with low <= high")
        self.register_buffer("coef_low", low.float().clone(), persistent=False)
        self.register_buffer("coef_high", high.float().clone(), persistent=False)

    def pool(self, y: Tensor) -> Tensor:
        """The last stage ``(B, C, h, w)`` -> the heads' input: its mean over the crop
        (``pool_grid`` 1), or the flattened grid of its features reduced by
        :attr:`pool_reduce`."""
        reduce = self.pool_reduce
        if reduce is None:
            return y.mean(dim=(2, 3))
        return F.adaptive_avg_pool2d(reduce(y), self.pool_grid).flatten(1)

    def forward(self, image: Tensor) -> DAD3DNetOutput:
        """``image (B, 3, S, S)`` normalised -> :class:`DAD3DNetOutput`."""
        x, taps = image, []
        for i, module in enumerate(self.stem):
            x = module(x)
            if i in self._taps:
                taps.append(x)
        s3 = taps[2]
        levels = [lat(t) for lat, t in zip(self.lateral, taps, strict=True)]
        levels.append(self.extra[0](levels[-1]))
        levels.append(self.extra[1](levels[-1]))
        levels = self.bifpn(levels)
        heatmaps = self.heatmap_head(levels[0])
        hm = torch.sigmoid(
            F.interpolate(heatmaps, size=s3.shape[-2:], mode="bilinear", align_corners=False)
        )
        fused = self.fusion(torch.cat([s3, levels[2], hm], dim=1)) * s3
        y = fused
        for module in self.tail:
            y = module(y)
        pooled = self.pool(y)
        params = self.params_head(pooled)
        if self.rotation_head is not None:
            assert self.rotation_slice is not None
            a = self.rotation_slice.start  # the shared head's output lacks the rotation
            rotation = self.rotation_head(pooled)
            params = torch.cat([params[:, :a], rotation, params[:, a:]], dim=1)
        landmarks = torch.sigmoid(self.landmarks_head(pooled)).view(-1, self.num_landmarks, 2)
        log_focal = None if self.focal_head is None else self.focal_head(pooled)
        anchor = None if self.anchor_head is None else self.anchor_head(pooled)
        raw = None
        if self.coef_low is not None and self.coef_high is not None:
            raw, k = params, self.coef_low.shape[0]
            bounded = torch.maximum(torch.minimum(raw[:, :k], self.coef_high), self.coef_low)
            params = torch.cat([bounded, raw[:, k:]], dim=1)
        return DAD3DNetOutput(
            params=params,
            landmarks=landmarks,
            heatmaps=heatmaps,
            log_focal=log_focal,
            anchor=anchor,
            params_raw=raw,
        )


def pose(vertices: Tensor, rotation: Tensor | None) -> Tensor:
    """Model-space vertices ``(*, V, 3)`` rotated by ``rotation`` ``(*, 3, 3)`` about the
    rotation centre (:data:`MESH_OFFSET`): ``(v + offset) R^T``, in the vertices' dtype;
    ``rotation`` ``None``: only moved by the offset (the head facing the camera)."""
    offset = torch.tensor(MESH_OFFSET, dtype=vertices.dtype, device=vertices.device)
    moved = vertices + offset
    return moved if rotation is None else moved @ rotation.transpose(-1, -2)


def pose_to_crop(
    vertices: Tensor, rotation: Tensor | None, scale: Tensor, translation: Tensor, size: int
) -> Tensor:
    """Model-space vertices ``(B, V, 3)`` :func:`pose` d by ``rotation`` ``(B, 3, 3)`` and
    projected by the weak-perspective camera (``scale`` ``(B, 1)``, ``translation``
    ``(B, 2)`` or ``(B, 3)``) into ``size``-pixel crops: ``(B, V, 3)`` x, y and depth."""
    return weak_perspective_to_crop(pose(vertices, rotation), scale, translation, size)


def decode(
    params: Tensor,
    spec: ParameterSpec,
    layer: HeadModelLayer,
    crop_size: int,
    *,
    zero_rotation: bool = False,
) -> tuple[Tensor, Tensor, HeadParams]:
    """Parameter vectors to model-space vertices and crop-pixel vertices.

    Returns:
        ``vertices (B, V, 3)`` posed by shape / expression / jaw only (model
        space), ``crop (B, V, 3)`` in crop pixels (``x, y`` and scaled depth),
        and the unpacked parameters.
    """
    p = spec.unpack(params)
    out = layer(shape=p.shape, expression=p.expression, jaw_pose=p.jaw)
    v = out.vertices
    R = None if zero_rotation else rotation_6d_to_matrix(p.rotation)
    return v, pose_to_crop(v, R, p.scale, p.translation, crop_size), p
