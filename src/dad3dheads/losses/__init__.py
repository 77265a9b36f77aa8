"""DAD-3DNet's losses: 3D shape + expression, reprojection, landmarks, heatmaps.

Default weights are the paper's (L3D 50, landmark L1 1, L_proj 0.05,
heatmap 1; the optional rotation term is 0) with the reductions used here:
every term is a MEAN (over batch, points and coordinates; L_proj in crop
pixels, landmarks in [0, 1] of the crop), as in the authors' release.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "awing_loss",
    "landmark_loss",
    "normalize_to_cube",
    "reprojection_loss",
    "rotation_loss",
    "soft_iou_loss",
    "vertices_3d_loss",
    "weighted_mean",
    "yaw_error_deg",
    "yaw_loss",
]


def normalize_to_cube(v: Tensor) -> Tensor:
    """Each mesh ``(B, N, 3)`` shifted and scaled (one factor) into the cube ``[-1, 1]^3``."""
    v = v - v.amin(dim=1, keepdim=True)
    v = v - 0.5 * v.amax(dim=1, keepdim=True)
    return v / v.amax(dim=(1, 2), keepdim=True).clamp_min(1e-12)


def weighted_mean(per_sample: Tensor, weights: Tensor | None) -> Tensor:
    """The mean of ``(B,)`` values, each weighted by ``weights`` ``(B,)`` (``None``: all 1);
    0 when every weight is 0 (a batch with no sample of that kind)."""
    if weights is None:
        return per_sample.mean()
    w = weights.to(per_sample.dtype)
    return (per_sample * w).sum() / w.sum().clamp_min(1e-6)


def vertices_3d_loss(
    pred: Tensor, target: Tensor, indices: Tensor, weights: Tensor | None = None
) -> Tensor:
    """MSE of unit-cube-normalised, zero-rotation vertices over ``indices`` (the head set);
    ``weights`` ``(B,)`` weight each sample (0: a sample without 3D ground truth)."""
    err = (normalize_to_cube(pred[:, indices]) - normalize_to_cube(target[:, indices])) ** 2
    return weighted_mean(err.mean(dim=(1, 2)), weights)


def reprojection_loss(
    pred_2d: Tensor,
    target_2d: Tensor,
    indices: Tensor,
    weights: Tensor | None = None,
) -> Tensor:
    """L1 of projected vertices in crop pixels over ``indices``, per-sample ``weights``
    ``(B,)`` as in :func:`vertices_3d_loss`."""
    err = torch.nn.functional.l1_loss(pred_2d[:, indices], target_2d[:, indices], reduction="none")
    return weighted_mean(err.mean(dim=(1, 2)), weights)


def rotation_loss(pred: Tensor, target: Tensor, weights: Tensor | None = None) -> Tensor:
    """Mean Frobenius distance ``||R_pred - R_gt||_F`` of ``(B, 3, 3)`` rotations.

    This equals the benchmark's pose error ``||I - R_pred R_gt^T||_F`` for
    rotations. Not one of the paper's losses (weight 0 in the ``paper``
    preset): the dataset's model-view matrices give the target rotation, and
    supervising it directly removes the bias a weak-perspective fit of
    perspective images has on the pose. A small epsilon keeps the gradient
    finite at zero error.
    """
    per_sample = torch.sqrt(((pred - target) ** 2).sum(dim=(-1, -2)) + 1e-8)
    return weighted_mean(per_sample, weights)


def landmark_loss(pred: Tensor, target: Tensor, visible: Tensor) -> Tensor:
    """L1 over the visible landmarks: ``pred``, ``target`` ``(B, L, 2)``, ``visible`` ``(B, L)``
    (bool, or float weights per point)."""
    w = visible.to(pred.dtype)[..., None]
    return ((pred - target).abs() * w).sum() / (2.0 * w.sum()).clamp_min(1.0)


def _point_mean(values: Tensor, weights: Tensor | None) -> Tensor:
    """Mean of ``(B, L)`` values, weighted per point by ``weights`` ``(B, L)`` when given."""
    if weights is None:
        return values.mean()
    w = weights.to(values.dtype)
    return (values * w).sum() / w.sum().clamp_min(1e-6)


def soft_iou_loss(logits: Tensor, target: Tensor, weights: Tensor | None = None) -> Tensor:
    """``1 - soft IoU`` of ``sigmoid(logits)`` and heatmaps ``(B, L, H, W)`` (the release);
    ``weights`` ``(B, L)`` weight each heatmap."""
    p = torch.sigmoid(logits).flatten(2)
    t = target.flatten(2)
    inter = (p * t).sum(-1)
    iou = (inter + 1e-6) / ((t * t).sum(-1) + (p * p).sum(-1) - inter + 1e-6)
    return _point_mean(1.0 - iou, weights)


def awing_loss(
    logits: Tensor,
    target: Tensor,
    alpha: float = 2.1,
    omega: float = 14.0,
    epsilon: float = 1.0,
    theta: float = 0.5,
    weights: Tensor | None = None,
) -> Tensor:
    """Adaptive Wing loss (Wang et al., ICCV 2019) on ``sigmoid(logits)`` (the paper);
    ``weights`` ``(B, L)`` weight each heatmap."""
    y = target
    y_hat = torch.sigmoid(logits)
    delta = (y - y_hat).abs()
    a = alpha - y
    A = omega * (1 / (1 + (theta / epsilon) ** a)) * a * ((theta / epsilon) ** (a - 1)) / epsilon
    C = theta * A - omega * torch.log1p((theta / epsilon) ** a)
    small = omega * torch.log1p((delta / epsilon) ** a)
    large = A * delta - C
    return _point_mean(torch.where(delta < theta, small, large).flatten(2).mean(-1), weights)


def _yaw_errors(pred: Tensor, target: Tensor, beyond: Tensor) -> Tensor:
    """Per sample, radians: ``|pred - target|`` wrapped to ``[0, pi]``; for a face
    labelled past 90 degrees (``beyond`` 1), whose label is only a lower bound, how
    far ``pred`` falls short of 90 degrees on the label's side (0 beyond it)."""
    diff = torch.remainder(pred - target + torch.pi, 2 * torch.pi) - torch.pi
    side = torch.sign(target)
    short = torch.relu(torch.pi / 2 - side * pred)
    return torch.where(beyond.to(torch.bool), short, diff.abs())


def yaw_loss(pred: Tensor, target: Tensor, beyond: Tensor, weights: Tensor | None = None) -> Tensor:
    """L1 of the yaw ``(B,)`` (radians) against a yaw label alone (AFLW), samples weighted
    by ``weights`` (0 for those without a label); labels past 90 degrees (``beyond``)
    are lower bounds (:func:`_yaw_errors`)."""
    return weighted_mean(_yaw_errors(pred, target, beyond), weights)


def yaw_error_deg(pred: Tensor, target: Tensor, beyond: Tensor) -> Tensor:
    """The per-sample yaw error of :func:`yaw_loss`, in degrees."""
    return torch.rad2deg(_yaw_errors(pred, target, beyond))
