"""The Lightning module and data module of DAD-3DNet training.

Nothing global: every setting comes from the :class:`ExperimentConfig`;
samplers and devices are left to Lightning (DDP through ``trainer.devices`` /
``num_nodes`` / ``strategy``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Timer
from torch import Tensor

from ..benchmark.metrics import zn_accuracy
from ..data.format import split_file
from ..data.torch_dataset import DAD3DHeadsDataset, batch_heatmaps, in_crop
from ..defaults import DEFAULT_SHIFT, LANDMARK_SOURCES, SHIFT_RANGE, ZOOM_RANGE
from ..errors import InputError
from ..geometry.crop import CropTransform
from ..geometry.projection import MESH_OFFSET, weak_perspective_to_crop
from ..geometry.rotations import (
    nearest_rotation,
    rotation_6d_to_matrix,
    rotation_frobenius_error,
)
from ..geometry.view import to_camera_frame, to_view_frame
from ..headmodel import (
    HeadAssets,
    HeadModelLayer,
    assets_from_model,
    coefficient_bounds,
    load_head_model,
)
from ..headmodel.symmetry import mirror_maps
from ..losses import (
    awing_loss,
    landmark_loss,
    reprojection_loss,
    rotation_loss,
    soft_iou_loss,
    vertices_3d_loss,
    weighted_mean,
)
from ..model import DAD3DNet, ParameterSpec, decode
from ..model.pretrained import load_pretrained_encoder
from .cache import (
    CachedSplit,
    MixedBatchSampler,
    augment_batch,
    flip_batch,
    normalize_batch,
    resize_batch,
    zoom_crops,
)
from .config import ExperimentConfig

log = logging.getLogger(__name__)


def diagonal_shifts(shift: float) -> tuple[tuple[float, float], ...]:
    """The test-time shifts of ``dad3d predict`` / ``predict-dataset`` (crop pixels):
    the crop itself for ``shift`` 0, else it and its four diagonal shifts by
    ``shift`` (a ``ValueError`` outside :data:`SHIFT_RANGE`)."""
    lo, hi = SHIFT_RANGE
    if not lo <= shift <= hi:
        raise InputError(f"shift must be in [{lo:g}, {hi:g}] crop pixels, got {shift}")
    if shift == 0:
        return ((0.0, 0.0),)
    s = float(shift)
    return ((0.0, 0.0), (s, s), (-s, -s), (s, -s), (-s, s))


def check_shifts(shifts: Sequence[Sequence[float]]) -> tuple[tuple[float, float], ...]:
    """``shifts`` as ``(dx, dy)`` float pairs, or a ``ValueError`` unless non-empty and
    each component within ``+-`` the top of :data:`SHIFT_RANGE`."""
    hi = SHIFT_RANGE[1]
    out = []
    for d in shifts:
        pair = tuple(float(v) for v in d)
        if len(pair) != 2 or not all(abs(v) <= hi for v in pair):
            raise InputError(f"shifts must be (dx, dy) pairs within +-{hi:g} crop pixels, got {d}")
        out.append(pair)
    if not out:
        raise InputError("shifts must not be empty (use ((0, 0),) for the crop itself)")
    return tuple(out)  # type: ignore[return-value]


def check_zooms(zooms: Sequence[float]) -> tuple[float, ...]:
    """``zooms`` as floats, or a ``ValueError`` unless non-empty and within :data:`ZOOM_RANGE`."""
    lo, hi = ZOOM_RANGE
    if not zooms or not all(lo <= z <= hi for z in zooms):
        raise InputError(f"zooms must be factors in [{lo:g}, {hi:g}], got {tuple(zooms)}")
    return tuple(float(z) for z in zooms)


__all__ = [
    "DEFAULT_SHIFT",
    "LANDMARK_SOURCES",
    "SHIFT_RANGE",
    "ZOOM_RANGE",
    "CropInference",
    "DAD3DDataModule",
    "DAD3DLightning",
    "check_shifts",
    "check_zooms",
    "diagonal_shifts",
    "load_assets",
]


@dataclass
class CropInference:
    """:meth:`DAD3DLightning.infer` on a batch of crops.

    Attributes:
        vertices: ``(B, V, 3)`` model space, shape / expression / jaw only.
        crop_points: ``(B, V, 3)`` the posed mesh in crop pixels (x, y, depth).
        params: the unpacked network parameters of one pass (the unflipped
            crop, unshifted, at zoom 1; else the first view).
        rotation_net: ``(B, 3, 3)`` the rotation in the network's frame.
        rotation: ``(B, 3, 3)`` the camera-frame rotation (the benchmark's).
        translation: ``(B, 2)`` the weak-perspective translation used.
        scale: ``(B, 1)`` the weak-perspective ``s`` used (the factor is ``1 + s``).
        focal: ``(B,)`` image-pixel focal lengths used, ``None`` for camera-frame models.
        landmarks: ``(B, 68, 2)`` crop pixels, from the source asked for
            (``mesh``: the decoded mesh's 68; ``head``: the landmark head's;
            ``fused``: their mean).
        anchor: ``(B, 2)`` where the viewing ray meets the crop, in the
            translation's units: the translation, or with an anchor head the
            translation plus its offset.
    """

    vertices: Tensor
    crop_points: Tensor
    landmarks: Tensor
    params: Any
    rotation_net: Tensor
    rotation: Tensor
    translation: Tensor
    focal: Tensor | None
    scale: Tensor
    anchor: Tensor


def load_assets(cfg: ExperimentConfig) -> tuple[Any, HeadAssets]:
    data = load_head_model(cfg.model.head_model)
    if cfg.model.assets:
        assets = HeadAssets.from_directory(cfg.model.assets)
        assets.check_model(data.num_vertices, data.name)
    else:
        assets = assets_from_model(data)
    return data, assets


def _cosine(t: float, floor: float) -> float:
    return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * min(max(t, 0.0), 1.0)))


def cosine_with_warmup(total: int, warmup: int, floor: float) -> Any:
    """LR factor per step: linear warm-up to 1 over ``warmup`` steps, cosine to ``floor``."""

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return _cosine((step - warmup) / max(total - warmup, 1), floor)

    return factor


def cosine_over_time(
    elapsed: Callable[[], float], budget_s: float, warmup: int, floor: float
) -> Any:
    """LR factor per step for a wall-clock budget: cosine from 1 to ``floor`` as
    ``elapsed()`` (seconds of training) goes from 0 to ``budget_s``, times a
    linear warm-up over the first ``warmup`` steps.

    The decay follows the clock, not a step count, so the run anneals fully
    however fast the machine is (a fixed-epoch cosine is cut mid-schedule by
    ``trainer.max_time_minutes`` on a slow or busy host). It depends only on
    the step and the clock, so a resumed run (Lightning restores its timer)
    continues the same curve.
    """

    def factor(step: int) -> float:
        warm = (step + 1) / warmup if step < warmup else 1.0
        return warm * _cosine(elapsed() / max(budget_s, 1e-9), floor)

    return factor


def train_timer(trainer: Any) -> Timer | None:
    """Lightning's :class:`Timer` (present with ``max_time``; restored on resume), or None."""
    return next((c for c in trainer.callbacks if isinstance(c, Timer)), None)


def training_progress(trainer: L.Trainer, cfg: ExperimentConfig) -> float:
    """The share of training done: of ``trainer.max_time_minutes`` of wall clock when
    set (:func:`train_timer`), else of the epochs."""
    minutes = cfg.trainer.max_time_minutes
    timer = train_timer(trainer)
    if minutes and timer is not None:
        return float(timer.time_elapsed("train")) / (60.0 * float(minutes))
    return trainer.current_epoch / max(int(trainer.max_epochs or 1), 1)


class DAD3DLightning(L.LightningModule):
    """DAD-3DNet with its losses, optimiser and benchmark-metric validation."""

    def __init__(self, config: dict[str, Any], init_pretrained: bool = True) -> None:
        """``init_pretrained=False`` skips ``model.pretrained`` (a checkpoint's weights follow)."""
        super().__init__()
        from .config import _build

        self.cfg = _build(config, "checkpoint config")
        self.save_hyperparameters({"config": self.cfg.to_dict()})
        data, assets = load_assets(self.cfg)
        m = self.cfg.model
        self.head_model_name = data.name
        self.head_model_hash = str(data.metadata.get("content_sha256", ""))
        self.layer = HeadModelLayer(data, num_shape=m.num_shape, num_expression=m.num_expression)
        self.spec = ParameterSpec.for_head_model(self.layer.num_shape, self.layer.num_expression)
        self.view_frame = m.rotation_frame == "view"
        state = load_pretrained_encoder(m.pretrained, m.encoder) if init_pretrained else None
        self.net = DAD3DNet(
            self.spec,
            m.encoder,
            feature_size=m.feature_size,
            bifpn_blocks=m.bifpn_blocks,
            pretrained_state=state,
            predict_focal=self.view_frame,
            heatmap_prior=m.heatmap_prior,
            head_channels=m.head_channels,
            head_dropout=m.head_dropout,
            pool_grid=m.pool_grid,
            fold_encoder_bn=m.fold_encoder_bn,
            freeze_stages=m.freeze_encoder_stages,
            rotation_head=m.rotation_head,
            rotation_channels=m.rotation_channels,
            anchor_head=m.anchor_head,
        ).to(memory_format=torch.channels_last)
        if m.bound_coefficients:
            bounds = coefficient_bounds(data, self.layer.num_shape, self.layer.num_expression)
            self.net.set_coefficient_bounds(*(torch.as_tensor(b) for b in bounds.as_vectors()))
        self.register_buffer(
            "head_idx", torch.as_tensor(assets.vertex_set("head")), persistent=False
        )
        idx, w = assets.landmarks_68.vertex_weights(assets.faces)
        self.register_buffer("lmk_idx", torch.as_tensor(idx), persistent=False)
        self.register_buffer("lmk_w", torch.as_tensor(w, dtype=torch.float32), persistent=False)
        self.assets = assets
        self._flip_maps: tuple[Tensor, Tensor] | bool | None = None

    def forward(self, image: Tensor) -> Any:
        return self.net(image)

    def landmarks68(self, points: Tensor) -> Tensor:
        """68 landmarks of ``(B, V, D)`` points (barycentric, any coordinates)."""
        return (points[:, self.lmk_idx] * self.lmk_w[None, :, :, None]).sum(2)

    def crop_to_image(self, crop_points: Tensor, transform: CropTransform) -> tuple[Tensor, Tensor]:
        """One head's ``(V, 3)`` crop-pixel points -> image pixels, and its 68 landmarks."""
        pts = transform.invert(crop_points.double())
        return pts, self.landmarks68(pts[None].float())[0].double()

    def warn_if_focal_unused(self, focal: float | None) -> None:
        """A focal length given to a camera-frame model has no effect: say so."""
        if focal is not None and not self.view_frame:
            log.warning(
                "a camera-frame model (model.rotation_frame=camera): focal_length is unused"
            )

    def camera_rotation(
        self,
        rotation: Tensor,
        translation: Tensor,
        log_focal: Tensor | None,
        crop: Tensor,
        image_size: Tensor,
        focal: float | None = None,
    ) -> tuple[Tensor, Tensor | None]:
        """Camera-frame rotations ``(B, 3, 3)`` (what the benchmark scores) and the focal
        lengths ``(B,)`` used, in image pixels (``None`` for a camera-frame model).

        With ``model.rotation_frame=camera`` the network's ``rotation`` is
        returned as it is. With ``view`` it is ``R_ray @ R_view``
        (:mod:`dad3dheads.geometry.view`): the ray through the head's anchor
        (the crop pixel ``(t + 1) / 2 * S`` of ``translation``, mapped to the
        image by ``crop`` ``(B, 5)``; a model with an anchor head passes its
        anchor, :attr:`CropInference.anchor`, instead), the principal point at the centre of
        ``image_size`` ``(B, 2)`` (W, H), and the focal length ``focal`` (a
        known camera) or else the network's estimate ``exp(log_focal) * S / crop_scale``.
        """
        if not self.view_frame:
            return rotation, None
        dt, dev = torch.float64, rotation.device
        crop, size = crop.to(dev, dt), image_size.to(dev, dt)
        S = self.cfg.model.image_size
        anchor = self.anchor_to_image(translation, crop)
        if focal is not None:
            f = torch.full((rotation.shape[0],), float(focal), dtype=dt, device=dev)
        elif log_focal is not None:
            f = torch.exp(log_focal[:, 0].to(dt)) * S / crop[:, 2]
        else:
            raise InputError("a view-frame model needs a focal length or its focal head")
        K = torch.stack((f, f, size[:, 0] / 2, size[:, 1] / 2), dim=-1)
        return to_camera_frame(rotation.to(dt), anchor, K).to(rotation.dtype), f

    def anchor_to_image(self, anchor: Tensor, crop: Tensor) -> Tensor:
        """Image pixels ``(B, 2)`` (float64) of an anchor in the translation's units
        (the crop pixel ``(t + 1) / 2 * S``, mapped by ``crop`` ``(B, 5)``); the
        inverse of :meth:`_anchor_target`."""
        crop = crop.to(torch.float64)
        pixel = (anchor[:, :2].to(crop) + 1.0) / 2.0 * self.cfg.model.image_size
        return (pixel - crop[:, 3:5]) / crop[:, 2:3] + crop[:, 0:2]

    def flip_maps(self) -> tuple[Tensor, Tensor] | None:
        """The head model's left/right vertex map and 68-landmark map, for flip averaging.

        ``None`` (with a warning, once) when the template is not left/right
        symmetric to within 1 mm: flip averaging then falls back to one pass.
        """
        if self._flip_maps is None:
            template = self.layer.v_template.T.double().cpu().numpy()
            try:
                self._flip_maps = mirror_maps(template, self.assets)
            except ValueError as exc:
                log.warning(
                    "%s head model: %s; flip averaging is off (one pass)", self.head_model_name, exc
                )
                self._flip_maps = False
        return self._flip_maps or None

    @torch.no_grad()
    def infer(
        self,
        images: Tensor,
        crop: Tensor,
        image_size: Tensor,
        focal: float | None = None,
        flip: bool = False,
        landmarks: str = "fused",
        zooms: Sequence[float] = (1.0,),
        shifts: Sequence[Sequence[float]] = ((0.0, 0.0),),
    ) -> CropInference:
        """Network + head layer on ImageNet-normalised crops ``(B, 3, S, S)``.

        ``crop`` ``(B, 5)`` and ``image_size`` ``(B, 2)`` place each crop in its
        image (for the viewing-ray correction). Test-time augmentation:
        ``flip`` also runs the mirrored crops, ``zooms`` the crops zoomed about
        their centre by each factor (black borders, as the training
        augmentation makes them), ``shifts`` the crops shifted by each ``(dx,
        dy)`` crop pixels after the zoom (:func:`diagonal_shifts` gives the CLI's
        five). Every pass is mapped back to the unflipped, unzoomed,
        unshifted crop and averaged there: model-space shapes (a mirrored one
        through the head model's mirror map), rotations by their chordal
        mean, the weak-perspective factor ``1 + s``, translation, log focal
        length and the landmark head's points; then the averaged shape is
        posed once. ``landmarks``: ``mesh``, ``head`` or ``fused``
        (:class:`CropInference`).
        """
        if landmarks not in LANDMARK_SOURCES:
            raise InputError(f"landmarks must be one of {LANDMARK_SOURCES}, got {landmarks!r}")
        zooms = check_zooms(zooms)
        offsets = check_shifts(shifts)
        S = self.cfg.model.image_size
        x = images.contiguous(memory_format=torch.channels_last)
        maps = self.flip_maps() if flip else None
        flips = (False, True) if maps is not None else (False,)
        M = torch.diag(torch.tensor([-1.0, 1.0, 1.0], device=x.device))
        sums: dict[str, Tensor] = {}
        first: Any = None
        for z in zooms:
            for d in offsets:
                xz = x if z == 1.0 and d == (0.0, 0.0) else zoom_crops(x, z, d)
                for mirrored in flips:
                    out = self.net(xz.flip(-1) if mirrored else xz)
                    v, _, p = decode(out.params, self.spec, self.layer, S)
                    if not mirrored and (first is None or (z == 1.0 and d == (0.0, 0.0))):
                        first = p
                    R = rotation_6d_to_matrix(p.rotation)
                    t, k, head = p.translation[:, :2], 1.0 + p.scale, out.landmarks * S
                    a = None if out.anchor is None else out.anchor.to(t.dtype)
                    if mirrored:
                        # the shapes are averaged in model space (the mirrored one through
                        # the mirror map), then posed by the averaged camera: averaging
                        # posed points instead blends two poses, which raised Chamfer on
                        # atypical poses of the fresh split from 3.53 to 4.82 (docs/experiments.md)
                        mm, lm = (m.to(x.device) for m in maps)  # type: ignore[union-attr]
                        Mr = M.to(R.dtype)
                        R, t, v = Mr @ R @ Mr, t * Mr.diagonal()[:2], v[:, mm] * Mr.diagonal()
                        a = None if a is None else a * Mr.diagonal()[:2]
                        head = head[:, lm]
                        head[..., 0] = S - head[..., 0]
                    # crop pixels q' = z (q - S/2) + S/2 + d: (1 + s) scales by z, the
                    # translation (crop pixel (t + 1) S / 2) moves by d, then scales by z;
                    # rotations (in the view frame, or the camera's) do not change
                    dt = torch.tensor(d, dtype=t.dtype, device=t.device)
                    terms = {
                        "R": R,
                        "t": (t - 2.0 * dt / S) / z,
                        "k": k / z,
                        "v": v,
                        "head": (head - dt.to(head.dtype) - S / 2) / z + S / 2,
                    }
                    if out.log_focal is not None:  # focal length in crop units: times z
                        terms["log_f"] = out.log_focal - math.log(z)
                    if a is not None:  # t + the offset, mapped back as t is
                        terms["anchor"] = (t + a - 2.0 * dt / S) / z
                    for name, value in terms.items():
                        sums[name] = sums[name] + value if name in sums else value
        n = len(zooms) * len(offsets) * len(flips)
        R = sums["R"] if n == 1 else nearest_rotation(sums["R"])
        t, v_model, head = sums["t"] / n, sums["v"] / n, sums["head"] / n
        log_f = sums["log_f"] / n if "log_f" in sums else None
        anchor = sums["anchor"] / n if "anchor" in sums else t
        offset = torch.tensor(MESH_OFFSET, dtype=v_model.dtype, device=v_model.device)
        scale = sums["k"] / n - 1.0
        crop_pts = weak_perspective_to_crop((v_model + offset) @ R.transpose(-1, -2), scale, t, S)
        mesh = self.landmarks68(crop_pts[..., :2])
        lmk = {"mesh": mesh, "head": head, "fused": (mesh + head) / 2}[landmarks]
        R_cam, f = self.camera_rotation(R, anchor, log_f, crop, image_size, focal=focal)
        return CropInference(v_model, crop_pts, lmk, first, R, R_cam, t, f, scale, anchor)

    def _rotation_target(self, batch: dict[str, Any]) -> Tensor:
        """GT rotation in the network's frame (camera, or the viewing ray's)."""
        R = batch["rotation"]
        if not self.view_frame:
            return R
        return to_view_frame(R.double(), batch["anchor"].double(), batch["intrinsics"].double())

    @staticmethod
    def _net_anchor(p: Any, out: Any) -> Tensor:
        """One pass's anchor, translation units: the (detached) translation, plus the
        anchor head's offset when the network has one."""
        t = p.translation[:, :2].detach()
        return t if out.anchor is None else t + out.anchor

    def _anchor_target(self, batch: dict[str, Any], size: int) -> Tensor:
        """The projected rotation centre ``(B, 2)`` in the translation's units (``size``
        px crops): the inverse of :meth:`anchor_to_image`."""
        crop = batch["crop"].to(torch.float64)
        pixel = (batch["anchor"].to(crop.dtype) - crop[:, 0:2]) * crop[:, 2:3] + crop[:, 3:5]
        return pixel * 2.0 / size - 1.0

    def _losses(self, batch: dict[str, Any]) -> tuple[dict[str, Tensor], Any, Tensor, Tensor]:
        """Every loss term of a batch. Batches may mix 3D samples with 2D-only ones
        (``sample_3d`` 0, :meth:`~dad3dheads.train.cache.CachedSplit.build_2d`): the 3D
        terms (vertices, reprojection, focal, anchor) weigh samples by ``sample_3d``,
        the rotation by ``rotation_weight``, and the 2D terms (landmark head,
        heatmaps, the mesh's 68 landmarks) weigh points by ``point_weight``."""
        out = self.net(batch["image"].contiguous(memory_format=torch.channels_last))
        S = batch["image"].shape[-1]  # model.image_size, or data.low_res_size early on
        # the crop-pixel losses in pixels of model.image_size at every resolution
        px = self.cfg.model.image_size / S
        v_model, crop, p = decode(out.params, self.spec, self.layer, S)
        c = self.cfg.loss
        B = batch["image"].shape[0]
        ones = torch.ones(B, device=crop.device)
        w3 = batch.get("sample_3d", ones).to(crop.dtype)
        pw = batch.get("point_weight")
        pw = torch.ones(B, 68, device=crop.device) if pw is None else pw.to(crop.dtype)
        heat = awing_loss if c.heatmap_loss == "awing" else soft_iou_loss
        terms = {
            "vertices_3d": vertices_3d_loss(v_model, batch["vertices"], self.head_idx, w3),
            "reprojection": px
            * reprojection_loss(
                crop[..., :2],
                batch["vertices_crop"],
                self.head_idx,
                smooth=c.smooth_reprojection,
                weights=w3,
            ),
            "landmarks": landmark_loss(
                out.landmarks, batch["landmarks_crop"] / S, batch["landmarks_visible"] * pw
            ),
            "heatmap": heat(out.heatmaps, batch["heatmaps"], weights=pw),
        }
        if c.mesh_landmarks > 0:  # the benchmark's 68 points of the decoded mesh, crop pixels
            err = (self.landmarks68(crop[..., :2]) - batch["landmarks_crop"].to(crop.dtype)).abs()
            terms["mesh_landmarks"] = px * (err * pw[..., None]).sum() / (2 * pw.sum()).clamp_min(1)
        if c.rotation > 0:
            R = rotation_6d_to_matrix(p.rotation)
            rw = batch.get("rotation_weight", ones).to(R.dtype)
            terms["rotation"] = rotation_loss(R, self._rotation_target(batch).to(R.dtype), rw)
        if out.log_focal is not None:
            fx, fy = batch["intrinsics"][:, 0], batch["intrinsics"][:, 1]
            target = torch.log(0.5 * (fx + fy) * batch["crop"][:, 2] / S).to(out.log_focal.dtype)
            terms["focal"] = weighted_mean((out.log_focal[:, 0] - target).abs(), w3)
        if out.anchor is not None:  # the translation is detached: the fit of the mesh stays
            pred = self._net_anchor(p, out)
            target = self._anchor_target(batch, S).to(pred.dtype)
            terms["anchor"] = weighted_mean((pred - target).abs().mean(-1), w3)
        if out.params_raw is not None and c.bounds > 0:  # raw outputs beyond the valid range
            # params is params_raw with the bounded entries clamped: elsewhere they are equal
            terms["bounds"] = ((out.params_raw - out.params) ** 2).sum(-1).mean()
        terms["loss"] = sum(getattr(c, k) * v for k, v in terms.items())  # type: ignore[assignment]
        return terms, p, crop, out

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> Tensor:
        terms, *_ = self._losses(batch)
        self.log_dict(
            {f"train/{k}": v for k, v in terms.items()},
            prog_bar=False,
            batch_size=batch["image"].shape[0],
        )
        self.log("train_loss", terms["loss"], prog_bar=True, batch_size=batch["image"].shape[0])
        return terms["loss"]

    def validation_step(
        self, batch: dict[str, Any], batch_idx: int, dataloader_idx: int = 0
    ) -> None:
        if dataloader_idx == 1:  # data.real_val: real photos, 2D landmarks only
            self._validate_2d(batch)
            return
        terms, p, crop, out = self._losses(batch)
        B = batch["image"].shape[0]
        once = {"batch_size": B, "sync_dist": True, "add_dataloader_idx": False}
        self.log_dict({f"val/{k}": v for k, v in terms.items()}, **once)
        self.log("val_loss", terms["loss"], prog_bar=True, **once)
        # benchmark metrics (crop pixels share the image's scale factor per sample)
        scale = batch["crop"][:, 2].to(crop.dtype)
        pred_l = self.landmarks68(crop[..., :2])
        gt_l = self.landmarks68(batch["vertices_crop"])
        bbox = batch["bbox"].to(crop.dtype)
        norm = torch.sqrt(bbox[:, 2] * bbox[:, 3]) * scale
        nme = ((pred_l - gt_l).norm(dim=-1).mean(-1) / norm * 100).mean()
        Rv = rotation_6d_to_matrix(p.rotation)
        R, _ = self.camera_rotation(
            Rv,
            self._net_anchor(p, out),
            out.log_focal,
            batch["crop"],
            batch["image_size"],
        )
        pose = rotation_frobenius_error(R, batch["rotation"].to(R.dtype)).mean()
        extra = {}
        if self.view_frame:
            target = self._rotation_target(batch).to(Rv.dtype)
            extra["val/pose_error_view"] = rotation_frobenius_error(Rv, target).mean()
        z5 = []
        for b in range(B):
            v = batch["vertices"][b].double()
            mv = batch["model_view"][b].double()
            gt_mv = v @ mv[:3, :3].T + mv[:3, 3]
            idx = self.head_idx
            z5.append(
                zn_accuracy(
                    -gt_mv[idx].cpu().numpy(), crop[b, idx].double().cpu().numpy(), (5,), "official"
                )[5]
            )
        self.log_dict(
            {
                "val/nme": nme,
                "val/pose_error": pose,
                "val/z5_accuracy": float(np.mean(z5)),
                **extra,
            },
            prog_bar=True,
            **once,
        )

    def _validate_2d(self, batch: dict[str, Any]) -> None:
        """Validation on 2D-only samples: their losses and the NME of all 68 and of the 51
        inner points over the ground truth's 68-point box (one pass, the landmarks fused
        from the mesh and the landmark head as ``dad3d predict`` does), in percent."""
        from ..benchmark.landmarks import landmark_nme

        terms, _, crop, out = self._losses(batch)
        B = batch["image"].shape[0]
        log = {
            f"val_real/{k}": v
            for k, v in terms.items()
            if k in ("loss", "landmarks", "mesh_landmarks", "heatmap", "bounds")
        }
        S = batch["image"].shape[-1]
        fused = (self.landmarks68(crop[..., :2]) + out.landmarks * S) / 2
        gt = batch["landmarks_crop"]
        rows = [
            landmark_nme(fused[b].detach().double().cpu().numpy(), gt[b].double().cpu().numpy())
            for b in range(B)
        ]
        for key in ("nme68", "nme51"):
            log[f"val_real/{key}"] = torch.tensor(float(np.mean([r[key] for r in rows])))
        self.log_dict(log, batch_size=B, sync_dist=True, add_dataloader_idx=False)

    def configure_optimizers(self) -> Any:
        o = self.cfg.optim
        opt = torch.optim.Adam(self.parameters(), lr=o.lr, weight_decay=o.weight_decay)
        if o.schedule in ("cosine", "cosine_time"):
            total = max(int(self.trainer.estimated_stepping_batches), 1)
            epochs = max(int(self.trainer.max_epochs or 1), 1)
            warm = int(o.warmup_epochs * total / epochs)
            if o.schedule == "cosine":
                lam = cosine_with_warmup(total, warm, o.min_lr_ratio)
            else:
                timer = train_timer(self.trainer)
                assert timer is not None  # Lightning adds one for max_time (set: _build checks)
                budget = 60.0 * float(self.cfg.trainer.max_time_minutes or 0)
                lam = cosine_over_time(
                    lambda: float(timer.time_elapsed("train")), budget, warm, o.min_lr_ratio
                )
            step = torch.optim.lr_scheduler.LambdaLR(opt, lam)
            return {"optimizer": opt, "lr_scheduler": {"scheduler": step, "interval": "step"}}
        sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
            opt, mode="min", factor=o.plateau_factor, patience=o.plateau_patience
        )
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "monitor": "val_loss"}}

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # update, not replace: callbacks (train/ema.py) write into it first
        checkpoint.setdefault("dad3d", {}).update(
            {
                "config": self.cfg.to_dict(),
                "head_model": self.head_model_name,
                "head_model_sha256": self.head_model_hash,
                "spec": [list(f) for f in self.spec.fields],
            }
        )


class DAD3DDataModule(L.LightningDataModule):
    def __init__(self, cfg: ExperimentConfig) -> None:
        super().__init__()
        self.cfg = cfg
        head, self.assets = load_assets(cfg)
        self._cache: dict[str, CachedSplit] = {}
        self._cache_source: dict[str, DAD3DHeadsDataset] = {}  # the records each was built from
        self.head = head
        self.mirror: tuple[Tensor, Tensor] | None = None
        d = cfg.data
        if d.aug_flip > 0 or (d.real_train and d.real_flip > 0):  # needs a symmetric model
            try:
                self.mirror = mirror_maps(head.v_template, self.assets)
            except ValueError as exc:
                raise InputError(
                    f"data.aug_flip / real_flip need a symmetric head model: {exc}"
                ) from exc

    def _dataset(self, split: str, train: bool, normalize: bool = True) -> DAD3DHeadsDataset:
        d = self.cfg.data
        return DAD3DHeadsDataset(
            d.root,
            split,
            self.assets,
            image_size=self.cfg.model.image_size,
            train=train,
            heatmap_sigma=d.heatmap_sigma,
            seed=None,
            normalize=normalize,
        )

    def _cached(self, split: str) -> CachedSplit:
        if split not in self._cache:
            ds = self._dataset(split, False, normalize=False)
            cache_dir = Path(self.cfg.trainer.out_dir) / "cache"
            self._cache[split] = CachedSplit.build(ds, cache_dir, self.cfg.data.num_workers)
            self._cache_source[split] = ds
        return self._cache[split]

    def _fitted_rotations(self, points: Tensor, weights: Tensor) -> Tensor:
        """Rotations ``(N, 3, 3)`` of the head model fitted to 2D landmarks (pseudo pose)."""
        from ..fitting import fitted_rotations

        return fitted_rotations(self.head, self.assets, points, weights)

    def _real(self, path: str) -> CachedSplit:
        """The cached 2D-only split of a landmark JSON (data.real_train / real_val)."""
        if path not in self._cache:
            from ..data.landmarks2d import Landmark2DDataset, read_landmark_json

            d = self.cfg.data
            ds = Landmark2DDataset(
                read_landmark_json(path), self.cfg.model.image_size, d.real_jaw_weight
            )
            pose = self._fitted_rotations if d.real_pose_weight > 0 else None
            self._cache[path] = CachedSplit.build_2d(
                ds,
                self.head.num_vertices,
                Path(self.cfg.trainer.out_dir) / "cache",
                d.num_workers,
                pose=pose,
                pose_weight=d.real_pose_weight,
                key=f"{Path(path).resolve()}|jaw {d.real_jaw_weight}|fit 40 v1",
            )
        return self._cache[path]

    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        """Training batches: the flip (``data.aug_flip``); cached batches also: zoom, shift
        and colour (training only), normalisation, visibility, heatmaps."""
        S = self.cfg.model.image_size
        a = self.cfg.data
        training = self.trainer is not None and self.trainer.training
        flipped = training and self.mirror is not None
        if flipped:
            if "sample_3d" in batch and a.real_train:  # each kind of sample its own share
                is_3d = batch["sample_3d"] > 0
                batch = flip_batch(batch, S, self.mirror, a.aug_flip, eligible=is_3d)  # type: ignore[arg-type]
                batch = flip_batch(batch, S, self.mirror, a.real_flip, eligible=~is_3d)  # type: ignore[arg-type]
            else:
                batch = flip_batch(batch, S, self.mirror, a.aug_flip)  # type: ignore[arg-type]
        if a.cache:
            if training:
                batch = augment_batch(
                    batch, S, zoom=a.aug_zoom, shift=a.aug_shift, color=a.aug_color
                )
                trainer = self.trainer
                assert trainer is not None  # training is only true with one
                if a.low_res_size and training_progress(trainer, self.cfg) < a.low_res_until:
                    batch = resize_batch(batch, S, a.low_res_size)
                    S = a.low_res_size
            batch["image"] = normalize_batch(batch["image"])
        elif not flipped:  # the per-sample pipeline's visibility and heatmaps stand
            return batch
        lc = batch["landmarks_crop"]
        visible = in_crop(lc, S)
        batch["landmarks_visible"] = visible
        batch["heatmaps"] = batch_heatmaps(lc, visible, S, 4, a.heatmap_sigma)
        return batch

    def sample_weights(self, dataset: DAD3DHeadsDataset) -> Tensor:
        """Per training sample, its ``data.oversample`` weight (1 for unlisted values).

        A ``ValueError`` names the split file when a record lacks the attribute or a
        listed value never occurs (a typo would otherwise oversample nothing)."""
        d = self.cfg.data
        name = d.oversample_attribute
        where = split_file(dataset.dataset_dir, dataset.split)
        values = []
        for rec in dataset.records:
            attrs = rec.attributes or {}
            if name not in attrs:
                raise InputError(
                    f"{where}: {rec.item_id} has no attribute {name!r} "
                    f"(data.oversample_attribute), needed by data.oversample"
                )
            values.append(str(attrs[name]).lower())
        weights = {str(k).lower(): float(v) for k, v in d.oversample.items()}
        unseen = sorted(set(weights) - set(values))
        if unseen:
            raise InputError(
                f"{where}: data.oversample lists {name} values {unseen} that no training "
                f"sample has; its values: {sorted(set(values))}"
            )
        return torch.tensor([weights.get(v, 1.0) for v in values], dtype=torch.float64)

    def train_dataloader(self) -> Any:
        d = self.cfg.data
        if d.cache:
            ds: Any = self._cached(d.train_split)
            records = self._cache_source[d.train_split]
        else:
            ds = records = self._dataset(d.train_split, True)
        if d.real_train:  # mixed batches: a fixed share of 2D-only real photos in each
            if d.oversample:
                raise InputError("data.oversample and data.real_train cannot be combined")
            real = self._real(d.real_train)
            k = round(d.real_share * d.batch_size)
            sampler = MixedBatchSampler(len(ds), len(real), d.batch_size, k, self.cfg.trainer.seed)
            return torch.utils.data.DataLoader(
                CachedSplit.concat([ds, real]), batch_sampler=sampler, num_workers=0
            )
        sampler = None
        if d.oversample:  # with replacement, an epoch's worth of draws
            if d.cache and ds.item_ids != [r.item_id for r in records.records]:
                raise InputError(  # the weights index the split's records
                    f"{split_file(records.dataset_dir, d.train_split)}: the preprocessing "
                    "cache does not hold the split's samples in its order"
                )
            w = self.sample_weights(records)
            sampler = torch.utils.data.WeightedRandomSampler(w.tolist(), len(w), replacement=True)
        return torch.utils.data.DataLoader(
            ds,
            batch_size=d.batch_size,
            shuffle=sampler is None,
            sampler=sampler,
            num_workers=0 if d.cache else d.num_workers,
            drop_last=True,
            persistent_workers=not d.cache and d.num_workers > 0,
        )

    def val_dataloader(self) -> Any:
        d = self.cfg.data
        if d.cache:
            synthetic = torch.utils.data.DataLoader(
                self._cached(d.val_split), batch_size=d.batch_size
            )
            if not d.real_val:
                return synthetic
            real = torch.utils.data.DataLoader(self._real(d.real_val), batch_size=d.batch_size)
            return [synthetic, real]
        ds = self._dataset(self.cfg.data.val_split, False)
        return torch.utils.data.DataLoader(
            ds, batch_size=self.cfg.data.batch_size, num_workers=self.cfg.data.num_workers
        )
