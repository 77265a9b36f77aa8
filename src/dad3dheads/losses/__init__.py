"""DAD-3DNet's losses: 3D shape + expression, reprojection, landmarks, heatmaps.

Default weights are the paper's (L3D 50, landmark L1 1, L_proj 0.05,
heatmap 1; the optional rotation term is 0) with the reductions used here:
every term is a MEAN (over batch, points and coordinates; L_proj in crop
pixels, landmarks in [0, 1] of the crop), as in the authors' release.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "LossWeights",
    "awing_loss",
    "landmark_loss",
    "normalize_to_cube",
    "reprojection_loss",
    "rotation_loss",
    "soft_iou_loss",
    "vertices_3d_loss",
]


@dataclass(frozen=True)
class LossWeights:
    vertices_3d: float = 50.0
    landmarks: float = 1.0
    reprojection: float = 0.05
    heatmap: float = 1.0


def normalize_to_cube(v: Tensor) -> Tensor:
    """Each mesh ``(B, N, 3)`` shifted and scaled (one factor) into the cube ``[-1, 1]^3``."""
    v = v - v.amin(dim=1, keepdim=True)
    v = v - 0.5 * v.amax(dim=1, keepdim=True)
    return v / v.amax(dim=(1, 2), keepdim=True).clamp_min(1e-12)


def vertices_3d_loss(pred: Tensor, target: Tensor, indices: Tensor) -> Tensor:
    """MSE of unit-cube-normalised, zero-rotation vertices over ``indices`` (the head set)."""
    return torch.mean(
        (normalize_to_cube(pred[:, indices]) - normalize_to_cube(target[:, indices])) ** 2
    )


def reprojection_loss(
    pred_2d: Tensor, target_2d: Tensor, indices: Tensor, smooth: bool = False
) -> Tensor:
    """L1 (or smooth L1) of projected vertices in crop pixels over ``indices``."""
    fn = torch.nn.functional.smooth_l1_loss if smooth else torch.nn.functional.l1_loss
    return fn(pred_2d[:, indices], target_2d[:, indices])


def rotation_loss(pred: Tensor, target: Tensor) -> Tensor:
    """Mean Frobenius distance ``||R_pred - R_gt||_F`` of ``(B, 3, 3)`` rotations.

    This equals the benchmark's pose error ``||I - R_pred R_gt^T||_F`` for
    rotations. Not one of the paper's losses (weight 0 in the ``paper``
    preset): the dataset's model-view matrices give the target rotation, and
    supervising it directly removes the bias a weak-perspective fit of
    perspective images has on the pose. A small epsilon keeps the gradient
    finite at zero error.
    """
    return torch.sqrt(((pred - target) ** 2).sum(dim=(-1, -2)) + 1e-8).mean()


def landmark_loss(pred: Tensor, target: Tensor, visible: Tensor) -> Tensor:
    """L1 over the visible landmarks: ``pred``, ``target`` ``(B, L, 2)``, ``visible`` ``(B, L)``."""
    w = visible.to(pred.dtype)[..., None]
    return ((pred - target).abs() * w).sum() / (2.0 * w.sum()).clamp_min(1.0)


def soft_iou_loss(logits: Tensor, target: Tensor) -> Tensor:
    """``1 - soft IoU`` of ``sigmoid(logits)`` and heatmaps ``(B, L, H, W)`` (the release)."""
    p = torch.sigmoid(logits).flatten(2)
    t = target.flatten(2)
    inter = (p * t).sum(-1)
    iou = (inter + 1e-6) / ((t * t).sum(-1) + (p * p).sum(-1) - inter + 1e-6)
    return 1.0 - iou.mean()


def awing_loss(
    logits: Tensor,
    target: Tensor,
    alpha: float = 2.1,
    omega: float = 14.0,
    epsilon: float = 1.0,
    theta: float = 0.5,
) -> Tensor:
    """Adaptive Wing loss (Wang et al., ICCV 2019) on ``sigmoid(logits)`` (the paper)."""
    y = target
    y_hat = torch.sigmoid(logits)
    delta = (y - y_hat).abs()
    a = alpha - y
    A = omega * (1 / (1 + (theta / epsilon) ** a)) * a * ((theta / epsilon) ** (a - 1)) / epsilon
    C = theta * A - omega * torch.log1p((theta / epsilon) ** a)
    small = omega * torch.log1p((delta / epsilon) ** a)
    large = A * delta - C
    return torch.where(delta < theta, small, large).mean()
