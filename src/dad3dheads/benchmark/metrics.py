"""The DAD-3DHeads benchmark metrics, computed exactly like the published script.

Definitions (``docs/conventions.md`` §13; frames in ``docs/conventions.md``
§2-§3), per sample:

* **NME** (``nme_reprojection``): mean over the 68 landmarks of
  ``|gt - pred|_2 / sqrt(bbox_w * bbox_h) * 100``; GT landmarks are the GT
  model-space vertices' 68 landmarks projected by ``MV``, ``P`` and the y flip.
* **Z_n accuracy**: GT = ``-(MV-space vertices)`` over the head set,
  prediction = submitted ``N_landmarks_3d`` over the same indices; a pair
  ``(i, k)`` agrees when ``(gt_i.z >= gt_k.z) == (pred_i.z >= pred_k.z)``.
  ``official`` (default) pairs vertex ``i`` in slot ``j = 1..n`` with the
  ``i``-th nearest neighbour of vertex ``j`` (the released code's argsort
  along the wrong axis; self at rank 0); ``knn`` pairs it with its own
  ``j``-th nearest neighbour (the paper's text).
* **Chamfer**: GT = all MV-space vertices scaled so that landmarks 39 and 42
  are 20 apart; the prediction is aligned by Procrustes on the 7 keypoints
  (similarity, reflection allowed when it fits better,
  ``v' = b v T + c``); value = mean over the GT face set of the SQUARED
  distance to the nearest aligned predicted vertex (one-sided).
* **Pose error**: ``|I - R_pred R_gt^T|_F`` with ``R_gt = (diag(1,-1,-1,1) MV)[:3, :3]``;
  also the angle in degrees.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..geometry.projection import model_view_to_vision_rotation, project_to_image

if TYPE_CHECKING:
    from torch import Tensor

__all__ = [
    "ZN_CURVE_N",
    "chamfer",
    "gt_rotation",
    "nme",
    "nme_batch",
    "pose_angle_deg",
    "pose_error",
    "procrustes_best",
    "project_points",
    "zn_accuracy",
]

ZN_CURVE_N = (1, 2, 5, 10, 20, 50)


def project_points(points: np.ndarray, mv: np.ndarray, P: np.ndarray, height: float) -> np.ndarray:
    """Model-space ``(N, 3)`` to y-down image pixels ``(N, 2)`` (the dataset formula,
    :func:`~dad3dheads.geometry.projection.project_to_image`)."""
    return project_to_image(points, mv, P, height)[0]


def nme(gt_2d: np.ndarray, pred_2d: np.ndarray, bbox: np.ndarray) -> float:
    """Reprojection NME (x100) of ``(68, 2)`` landmarks with the ``sqrt(w * h)`` normaliser."""
    d = np.linalg.norm(gt_2d - pred_2d, axis=1)
    return float(np.mean(d / np.sqrt(bbox[2] * bbox[3])) * 100.0)


def nme_batch(gt_2d: Tensor, pred_2d: Tensor, bbox: Tensor, scale: Tensor | None = None) -> Tensor:
    """:func:`nme` of a batch, in torch (differentiable, on any device): ``(B,)``.

    ``gt_2d``, ``pred_2d`` ``(B, 68, 2)``; ``bbox`` ``(B, 4)`` ``[x, y, w, h]`` in image
    pixels. ``scale`` ``(B,)``, given, is the crop transforms' scale of landmarks in
    crop pixels: the normaliser is then that of the box in crop pixels,
    ``sqrt(w * h) * scale``. Same definition and order of operations as :func:`nme`.
    """
    norm = (bbox[:, 2] * bbox[:, 3]).sqrt()
    if scale is not None:
        norm = norm * scale
    d = (gt_2d - pred_2d).norm(dim=-1)
    return (d / norm[:, None]).mean(-1) * 100.0


def gt_rotation(mv: np.ndarray) -> np.ndarray:
    """The ground truth's vision-frame rotation ``F @ MV[:3, :3]`` (conventions §3)."""
    return model_view_to_vision_rotation(mv)


def pose_error(R_pred: np.ndarray, R_gt: np.ndarray) -> float:
    return float(np.linalg.norm(np.eye(3) - R_pred @ R_gt.T, "fro"))


def pose_angle_deg(R_pred: np.ndarray, R_gt: np.ndarray) -> float:
    rel = R_pred @ R_gt.T
    cos = (np.trace(rel) - 1.0) / 2.0
    skew = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    return float(np.degrees(np.arctan2(np.linalg.norm(skew) / 2.0, cos)))


#: columns of the distance matrix computed for the official Z_n pairing
#: (:func:`_zn_partners_official`)
_ZN_CDIST_COLUMNS = 64


def _zn_partners_official(gt: np.ndarray, n: int) -> np.ndarray:
    """``(N, n)``: partner of ``i`` in slot ``j`` = the i-th nearest point to point ``j``.

    Computed as the released code does, in float32 with ``torch.cdist`` and
    ``torch.argsort`` along the first axis, but only for the columns used. The
    release takes ``cdist`` of all points against all; its matrix-product path
    rounds differently for very narrow products (against only the ``n``
    points: ~1e-6, which on an AVX2 CPU reordered near-equidistant mesh points,
    Z5 0.92555 against the release's 0.92573 on the equivalence test). From 16
    columns on, the columns used came out bitwise equal to the full matrix's
    (1,000 to 5,023 points), so the first 64 points are taken: as the full
    matrix, at a small fraction of its cost.
    """
    import torch

    g = torch.from_numpy(np.ascontiguousarray(gt, dtype=np.float32))
    width = min(len(g), max(_ZN_CDIST_COLUMNS, n + 1))
    d = torch.cdist(g, g[:width])[:, 1 : n + 1]  # (N, n): distances to points 1..n
    return torch.argsort(d, dim=0).numpy()  # column j-1: points sorted by distance to j


def zn_accuracy(
    gt_head: np.ndarray, pred_head: np.ndarray, ns: tuple[int, ...] = (5,), mode: str = "official"
) -> dict[int, float]:
    """Z_n accuracy for each ``n`` in ``ns``.

    Args:
        gt_head: ``(N, 3)`` GT points (already negated MV-space vertices).
        pred_head: ``(N, 3)`` predicted points in the same order.
        ns: the ``n`` values.
        mode: ``"official"`` or ``"knn"``.
    """
    if gt_head.shape != pred_head.shape:
        raise InputError(
            f"Z_n needs matching point sets, got {gt_head.shape} and {pred_head.shape}"
        )
    nmax = max(ns)
    if mode == "official":
        partners = _zn_partners_official(gt_head, nmax)
    elif mode == "knn":
        _, idx = cKDTree(gt_head).query(gt_head, k=nmax + 1)
        # drop self (rank 0); exact duplicates keep their order from the tree
        partners = idx[:, 1:]
    else:
        raise InputError(f"mode must be 'official' or 'knn', got {mode!r}")
    gz, pz = gt_head[:, 2], pred_head[:, 2]
    agree = (gz[:, None] >= gz[partners]) == (pz[:, None] >= pz[partners])  # (N, nmax)
    cum = np.cumsum(agree.mean(axis=0))
    return {n: float(cum[n - 1] / n) for n in ns}


def procrustes_best(X: np.ndarray, Y: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity ``(b, T, c)`` with ``b Y T + c ~ X``, reflection allowed (MATLAB's 'best')."""
    import torch

    from ..geometry.procrustes import similarity_procrustes

    fit = similarity_procrustes(
        torch.from_numpy(np.asarray(Y, np.float64)),
        torch.from_numpy(np.asarray(X, np.float64)),
        allow_reflection=True,
    )
    return float(fit.scale), fit.rotation.numpy(), fit.translation.numpy()


def chamfer(
    gt_mv: np.ndarray,
    pred_vertices: np.ndarray,
    pred_kp7: np.ndarray,
    gt_kp7_fn: Callable[[np.ndarray], np.ndarray],
    face_indices: np.ndarray,
) -> float:
    """The benchmark's one-sided squared Chamfer distance (see the module docstring).

    Args:
        gt_mv: ``(V, 3)`` GT vertices in MV space.
        pred_vertices: ``(M, 3)`` submitted vertices.
        pred_kp7: ``(7, 3)`` submitted keypoints.
        gt_kp7_fn: vertices ``(V, 3)`` -> their 7 keypoints ``(7, 3)`` (landmark embedding).
        face_indices: the GT face set.

    Returns:
        The distance; NaN when the alignment is not finite (degenerate keypoints,
        overflowing numbers), for the caller to refuse.
    """
    kp = gt_kp7_fn(gt_mv)
    gap = float(np.linalg.norm(kp[1] - kp[2]))
    if not (gap > 0 and np.isfinite(kp).all()):
        return float("nan")  # the GT eye corners coincide: no scale to normalise by
    scale = 20.0 / gap
    gt = gt_mv * scale
    b, T, c = procrustes_best(kp * scale, pred_kp7)
    aligned = b * pred_vertices @ T + c
    if not (np.isfinite(aligned).all() and np.isfinite(gt).all()):
        return float("nan")  # the k-d tree refuses non-finite points
    tree = cKDTree(aligned, balanced_tree=False, compact_nodes=False)
    d, _ = tree.query(gt[face_indices], k=1)
    return float(np.mean(d**2))
