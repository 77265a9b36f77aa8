"""The Lightning module of DAD-3DNet training (the data: :mod:`dad3dheads.train.datamodule`).

Nothing global: every setting comes from the :class:`ExperimentConfig`;
samplers and devices are left to Lightning (DDP through ``trainer.devices`` /
``num_nodes`` / ``strategy``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Timer
from torch import Tensor

from ..benchmark.metrics import nme_batch, zn_accuracy
from ..geometry.crop import CropBatch
from ..geometry.euler import matrix_to_euler
from ..geometry.rotations import (
    rotation_6d_to_matrix,
    rotation_frobenius_error,
)
from ..geometry.view import to_view_frame
from ..headmodel import (
    HeadAssets,
    HeadModelLayer,
)
from ..losses import (
    awing_loss,
    landmark_loss,
    reprojection_loss,
    rotation_loss,
    soft_iou_loss,
    vertices_3d_loss,
    weighted_mean,
    yaw_error_deg,
    yaw_loss,
)
from ..model import DAD3DNet, DAD3DNetOutput, HeadParams, ParameterSpec, decode
from ..model.checkpoint import checkpoint_meta, head_model_and_assets
from ..model.pretrained import load_pretrained_encoder
from ..model.regressor import HeadRegressor
from .config import ExperimentConfig, build_config

log = logging.getLogger(__name__)


__all__ = [
    "DAD3DLightning",
    "load_assets",
]


def head_yaw(R: Tensor) -> Tensor:
    """The yaw ``(B,)`` (radians, our ``dad3d`` convention, docs/conventions.md §7) of
    rotations ``(B, 3, 3)``; differentiable."""
    return matrix_to_euler(R, "dad3d")[..., 0]


def load_assets(cfg: ExperimentConfig) -> tuple[Any, HeadAssets]:
    """The head model and topology assets of an experiment's model config."""
    return head_model_and_assets(cfg.model)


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


class DAD3DLightning(L.LightningModule):
    """DAD-3DNet with its losses, optimiser and benchmark-metric validation."""

    def __init__(self, config: dict[str, Any], init_pretrained: bool = True) -> None:
        """``init_pretrained=False`` skips ``model.pretrained`` (a checkpoint's weights follow)."""
        super().__init__()
        self.cfg = build_config(config, "checkpoint config")
        self.save_hyperparameters({"config": self.cfg.to_dict()})
        m = self.cfg.model
        data, assets = head_model_and_assets(m)
        state = load_pretrained_encoder(m.pretrained, m.encoder) if init_pretrained else None
        self.model = HeadRegressor(m, data, assets, pretrained_state=state)
        self.view_frame = self.model.view_frame

    # the network and its decoder live in self.model (model/regressor.py)
    @property
    def net(self) -> DAD3DNet:
        return self.model.net

    @net.setter
    def net(self, value: DAD3DNet) -> None:
        self.model.net = value

    @property
    def layer(self) -> HeadModelLayer:
        return self.model.layer

    @property
    def spec(self) -> ParameterSpec:
        return self.model.spec

    @property
    def assets(self) -> HeadAssets:
        return self.model.assets

    @property
    def head_idx(self) -> Tensor:
        return self.model.head_idx

    @property
    def head_model_name(self) -> str:
        return self.model.head_model_name

    @property
    def head_model_hash(self) -> str:
        return self.model.head_model_hash

    def forward(self, image: Tensor) -> Any:
        return self.net(image)

    def landmarks68(self, points: Tensor) -> Tensor:
        return self.model.landmarks68(points)

    def camera_rotation(self, *args: Any, **kwargs: Any) -> tuple[Tensor, Tensor | None]:
        return self.model.camera_rotation(*args, **kwargs)

    def flip_maps(self) -> tuple[Tensor, Tensor] | None:
        return self.model.flip_maps()

    def _rotation_target(self, batch: dict[str, Any]) -> Tensor:
        """GT rotation in the network's frame (camera, or the viewing ray's)."""
        R = batch["rotation"]
        if not self.view_frame:
            return R
        return to_view_frame(R.double(), batch["anchor"].double(), batch["intrinsics"].double())

    def _losses(
        self, batch: dict[str, Any]
    ) -> tuple[dict[str, Tensor], HeadParams, Tensor, DAD3DNetOutput]:
        """Every loss term of a batch. Batches may mix 3D samples with 2D-only ones
        (``sample_3d`` 0, :meth:`~dad3dheads.train.cache.CachedSplit.build_2d`): the 3D
        terms (vertices, reprojection, focal) weigh samples by ``sample_3d``,
        the rotation by ``rotation_weight``, and the 2D terms (landmark head,
        heatmaps, the mesh's 68 landmarks) weigh points by ``point_weight``."""
        out = self.net(batch["image"].contiguous(memory_format=torch.channels_last))
        S = batch["image"].shape[-1]  # model.image_size
        v_model, v_crop, p = decode(out.params, self.spec, self.layer, S)
        c = self.cfg.loss
        B = batch["image"].shape[0]
        ones = torch.ones(B, device=v_crop.device)
        w3 = batch.get("sample_3d", ones).to(v_crop.dtype)
        pw = batch.get("point_weight")
        pw = torch.ones(B, 68, device=v_crop.device) if pw is None else pw.to(v_crop.dtype)
        heat = awing_loss if c.heatmap_loss == "awing" else soft_iou_loss
        terms = {
            "vertices_3d": vertices_3d_loss(v_model, batch["vertices"], self.head_idx, w3),
            "reprojection": reprojection_loss(
                v_crop[..., :2],
                batch["vertices_crop"],
                self.head_idx,
                weights=w3,
            ),
            "landmarks": landmark_loss(
                out.landmarks, batch["landmarks_crop"] / S, batch["landmarks_visible"] * pw
            ),
            "heatmap": heat(out.heatmaps, batch["heatmaps"], weights=pw),
        }
        if c.mesh_landmarks > 0:  # the benchmark's 68 points of the decoded mesh, crop pixels
            err = (
                self.landmarks68(v_crop[..., :2]) - batch["landmarks_crop"].to(v_crop.dtype)
            ).abs()
            terms["mesh_landmarks"] = (err * pw[..., None]).sum() / (2 * pw.sum()).clamp_min(1)
        if c.rotation > 0:
            R = rotation_6d_to_matrix(p.rotation)
            rw = batch.get("rotation_weight", ones).to(R.dtype)
            terms["rotation"] = rotation_loss(R, self._rotation_target(batch).to(R.dtype), rw)
        if c.yaw > 0 and "yaw_weight" in batch:
            yw = batch["yaw_weight"].to(v_crop.dtype)
            yaw = head_yaw(rotation_6d_to_matrix(p.rotation))
            terms["yaw"] = yaw_loss(yaw, batch["yaw"].to(yaw.dtype), batch["yaw_beyond"], yw)
        if out.log_focal is not None:
            fx, fy = batch["intrinsics"][:, 0], batch["intrinsics"][:, 1]
            crop_scale = CropBatch.from_packed(batch["crop"]).scale
            target = torch.log(0.5 * (fx + fy) * crop_scale / S).to(out.log_focal.dtype)
            terms["focal"] = weighted_mean((out.log_focal[:, 0] - target).abs(), w3)
        if out.params_raw is not None and c.bounds > 0:  # raw outputs beyond the valid range
            # params is params_raw with the bounded entries clamped: elsewhere they are equal
            terms["bounds"] = ((out.params_raw - out.params) ** 2).sum(-1).mean()
        loss = torch.zeros((), device=v_crop.device, dtype=v_crop.dtype)
        for k, v in terms.items():
            loss = loss + getattr(c, k) * v
        terms["loss"] = loss
        return terms, p, v_crop, out

    def on_train_epoch_start(self) -> None:
        """Each epoch its own random boxes (``data.cache`` false), the same again for the
        same ``trainer.seed`` and epoch."""
        datamodule = getattr(self.trainer, "datamodule", None)
        if datamodule is not None and hasattr(datamodule, "set_epoch"):
            datamodule.set_epoch(self.current_epoch)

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
        if dataloader_idx >= 1:  # data.real_val: real photos, 2D landmarks only
            suffix = "" if dataloader_idx == 1 else str(dataloader_idx)
            self._validate_2d(batch, f"val_real{suffix}")
            return
        terms, p, v_crop, out = self._losses(batch)
        B = batch["image"].shape[0]
        once = {"batch_size": B, "sync_dist": True, "add_dataloader_idx": False}
        self.log_dict({f"val/{k}": v for k, v in terms.items()}, **once)
        self.log("val_loss", terms["loss"], prog_bar=True, **once)
        # benchmark metrics (crop pixels share the image's scale factor per sample)
        crops = CropBatch.from_packed(batch["crop"])
        pred_l = self.landmarks68(v_crop[..., :2])
        gt_l = self.landmarks68(batch["vertices_crop"])
        bbox = batch["bbox"].to(v_crop.dtype)
        nme = nme_batch(gt_l, pred_l, bbox, scale=crops.scale.to(v_crop.dtype)).mean()
        Rv = rotation_6d_to_matrix(p.rotation)
        R, _ = self.camera_rotation(
            Rv,
            p.translation[:, :2].detach(),  # the anchor: where the viewing ray meets the crop
            out.log_focal,
            crops,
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
                    -gt_mv[idx].cpu().numpy(),
                    v_crop[b, idx].double().cpu().numpy(),
                    (5,),
                    "official",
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

    def _validate_2d(self, batch: dict[str, Any], prefix: str) -> None:
        """Validation on 2D-only samples: their losses and the NME of all 68 and of the 51
        inner points (the points each sample has) over the box of its ground-truth points
        (one pass, the landmarks fused from the mesh and the landmark head as ``dad3d
        predict`` does), in percent. Samples with a yaw label alone (AFLW) also give the
        yaw's absolute error (degrees) and, per yaw band of the label, the NME and yaw
        error (``{prefix}/nme68_30-60``, ...) with ``{prefix}/select``, the mean of the
        bands' NME68, at the end of the epoch (:meth:`on_validation_epoch_end`)."""
        from ..benchmark.landmarks import landmark_nme

        terms, p, v_crop, out = self._losses(batch)
        B = batch["image"].shape[0]
        log = {
            f"{prefix}/{k}": v
            for k, v in terms.items()
            if k in ("loss", "landmarks", "mesh_landmarks", "heatmap", "bounds", "yaw")
        }
        S = batch["image"].shape[-1]
        fused = (self.landmarks68(v_crop[..., :2]) + out.landmarks * S) / 2
        gt = batch["landmarks_crop"]
        vis = batch["point_weight"] > 0
        rows = [
            landmark_nme(
                fused[b].detach().double().cpu().numpy(),
                gt[b].double().cpu().numpy(),
                vis[b].cpu().numpy(),
            )
            for b in range(B)
        ]
        for key in ("nme68", "nme51"):
            log[f"{prefix}/{key}"] = torch.tensor(float(np.nanmean([r[key] for r in rows])))
        self.log_dict(log, batch_size=B, sync_dist=True, add_dataloader_idx=False)
        if "yaw_weight" in batch and bool((batch["yaw_weight"] > 0).any()):
            pred = head_yaw(rotation_6d_to_matrix(p.rotation).double())
            err = yaw_error_deg(pred, batch["yaw"].double(), batch["yaw_beyond"])
            acc = self._yaw_rows.setdefault(prefix, [])
            for b in range(B):
                if batch["yaw_weight"][b] > 0:
                    label = math.degrees(abs(float(batch["yaw"][b])))
                    acc.append((label, rows[b]["nme68"], float(err[b])))

    def on_validation_epoch_start(self) -> None:
        self._yaw_rows: dict[str, list[tuple[float, float, float]]] = {}

    def on_validation_epoch_end(self) -> None:
        """The per-yaw-band figures of the 2D validation sets with yaw labels."""
        from ..benchmark.landmarks import YAW_BANDS

        for prefix, rows in getattr(self, "_yaw_rows", {}).items():
            arr = np.asarray(rows, dtype=np.float64)
            log = {f"{prefix}/yaw_mae": float(np.mean(arr[:, 2]))}
            band_nme = []
            for k, (lo, hi) in enumerate(YAW_BANDS):
                last = k == len(YAW_BANDS) - 1
                sel = (arr[:, 0] >= lo) & ((arr[:, 0] < hi) | last)
                if not sel.any():
                    continue
                name = f"{lo:g}-{hi:g}"
                log[f"{prefix}/nme68_{name}"] = float(np.nanmean(arr[sel, 1]))
                log[f"{prefix}/yaw_mae_{name}"] = float(np.mean(arr[sel, 2]))
                band_nme.append(log[f"{prefix}/nme68_{name}"])
            log[f"{prefix}/select"] = float(np.mean(band_nme))
            self.log_dict({k: torch.tensor(v) for k, v in log.items()}, sync_dist=True)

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
                assert (
                    timer is not None
                )  # Lightning adds one for max_time (set: build_config checks)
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
        checkpoint.setdefault("dad3d", {}).update(checkpoint_meta(self.model, self.cfg.to_dict()))

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # checkpoints from before the network moved into self.model keep it under "net."
        state = checkpoint.get("state_dict", {})
        for key in [k for k in state if k.startswith("net.")]:
            state["model." + key] = state.pop(key)
