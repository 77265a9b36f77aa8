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
* ``heatmap_prior``: the heatmap logits' bias starts at ``logit(prior)``
  (RetinaNet's prior initialisation). From the default 0 every heatmap is 0.5
  everywhere, the soft IoU is about 0.05 and barely moves, and on 2 CPU cores
  the heatmap loss stayed flat for ~5 epochs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import InputError
from ..geometry.projection import MESH_OFFSET, weak_perspective_to_crop
from ..geometry.rotations import rotation_6d_to_matrix
from ..headmodel.layer import HeadModelLayer
from ..headmodel.posing import pose_vertices
from .blocks import (
    BiFPNBlock,
    _ConvBNAct,
    create_backbone,
    grid_reduce,
    regression_head,
    split_backbone,
)
from .spec import HeadParams, ParameterSpec

__all__ = ["MESH_OFFSET", "DAD3DNet", "DAD3DNetOutput", "decode", "pose_to_crop"]


@dataclass
class DAD3DNetOutput:
    """Network outputs. Shapes: ``params (B, P)``, ``landmarks (B, 68, 2)`` in [0, 1],
    ``heatmaps (B, 68, S/4, S/4)`` (logits), ``log_focal (B, 1)`` or ``None``.
    With coefficient bounds (:meth:`DAD3DNet.set_coefficient_bounds`) ``params``
    has its shape / expression / jaw entries clamped into them and
    ``params_raw`` is the heads' output before the clamp (for the penalty that
    keeps it near the range); otherwise ``params_raw`` is ``None``."""

    params: Tensor
    landmarks: Tensor
    heatmaps: Tensor
    log_focal: Tensor | None = None
    params_raw: Tensor | None = None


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
    ) -> None:
        super().__init__()
        # the builders run in the order of the state dict's keys (and of the random
        # initialisation): checkpoints and seeded runs depend on it
        self.spec = spec
        self.num_landmarks = num_landmarks
        self.register_buffer("coef_low", None, persistent=False)
        self.register_buffer("coef_high", None, persistent=False)
        self._build_encoder(encoder, pretrained_state)
        self._build_bifpn(feature_size, bifpn_blocks)
        self._build_heatmaps_and_fusion(feature_size, num_landmarks)
        pooled = self._build_pooling(pool_grid)
        self._build_heads(
            pooled,
            head_dropout,
            rotation_head=rotation_head,
            predict_focal=predict_focal,
        )
        if heatmap_prior is not None:
            self._init_heatmap_prior(heatmap_prior)

    def _build_encoder(self, encoder: str, pretrained_state: dict[str, Tensor] | None) -> None:
        """The encoder, split into :attr:`stem` (up to stage 3, whose stage outputs
        :attr:`_taps` marks) and :attr:`tail` (stage 4, after the fusion)."""
        backbone, flattened = create_backbone(encoder, pretrained_state)
        channels, stem, tail, taps = split_backbone(backbone, flattened)
        self.channels = channels  # strides 4, 8, 16, 32
        self.stem = nn.ModuleList(stem)
        self.tail = nn.ModuleList(tail)
        self._taps = set(taps)

    def _build_bifpn(self, feature_size: int, bifpn_blocks: int) -> None:
        """The BiFPN over five levels: 1x1 laterals of stages 1-3, two down-sampled extra
        levels, ``bifpn_blocks`` repeats."""
        c1, c2, c3, _ = self.channels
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

    def _build_heatmaps_and_fusion(self, feature_size: int, num_landmarks: int) -> None:
        """The heatmap head (stride-4 level) and the 1x1 fusion conv of stage 3, the
        stride-16 level and the heatmaps back to the stage-3 width."""
        c3 = self.channels[2]
        self.heatmap_head = nn.Sequential(
            _ConvBNAct(feature_size, feature_size), nn.Conv2d(feature_size, num_landmarks, 1)
        )
        self.fusion = nn.Conv2d(c3 + feature_size + num_landmarks, c3, 1)

    def _build_pooling(self, pool_grid: int) -> int:
        """The pooling of the last stage for the heads (:meth:`pool`); returns the width
        of the heads' input."""
        pooled = self.channels[3]
        if pool_grid < 1:
            raise InputError(f"pool_grid must be >= 1, got {pool_grid}")
        self.pool_grid = pool_grid
        self.pool_reduce: nn.Sequential | None = None
        if pool_grid > 1:
            self.pool_reduce = grid_reduce(pooled, POOL_GRID_CHANNELS)
            pooled = POOL_GRID_CHANNELS * pool_grid * pool_grid
        return pooled

    def _build_heads(
        self,
        pooled: int,
        dropout: float,
        *,
        rotation_head: bool,
        predict_focal: bool,
    ) -> None:
        """The regression heads on the pooled features: the parameter vector (with the
        rotation from a head of its own if ``rotation_head``), the 2D landmarks, and the
        optional focal-length head."""
        self.rotation_slice: slice | None = None
        self.rotation_head: nn.Sequential | None = None
        if rotation_head:
            self.rotation_slice = self.spec.slices()["rotation"]
            width = self.rotation_slice.stop - self.rotation_slice.start
            self.rotation_head = regression_head(pooled, width, dropout)
            self.params_head = regression_head(pooled, self.spec.size - width, dropout)
        else:
            self.params_head = regression_head(pooled, self.spec.size, dropout)
        self.landmarks_head = regression_head(pooled, 2 * self.num_landmarks, dropout)
        self.focal_head = regression_head(pooled, 1, dropout) if predict_focal else None

    def _init_heatmap_prior(self, heatmap_prior: float) -> None:
        """Start the heatmap logits' bias at ``logit(heatmap_prior)`` (module docstring)."""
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
            params_raw=raw,
        )


def pose_to_crop(
    vertices: Tensor,
    rotation: Tensor | None,
    scale: Tensor,
    translation: Tensor,
    size: int,
    *,
    planar: bool = False,
) -> Tensor:
    """Model-space vertices ``(B, V, 3)`` posed by ``rotation`` ``(B, 3, 3)``
    (:func:`~dad3dheads.headmodel.posing.pose_vertices`, about :data:`MESH_OFFSET`) and
    projected by the weak-perspective camera (``scale`` ``(B, 1)``, ``translation``
    ``(B, 2)`` or ``(B, 3)``) into ``size``-pixel crops: ``(B, V, 3)`` x, y and depth.
    ``planar``: vertices and result are coordinate planes ``(B, 3, V)`` (the ONNX graph's
    layout)."""
    posed = pose_vertices(vertices, rotation, planar=planar)
    return weak_perspective_to_crop(posed, scale, translation, size, planar=planar)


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
