"""Rotation representations and conversions.

Conventions (see ``docs/conventions.md``, section "Rotations"):

* Column vectors: a rotation matrix ``R`` maps a point ``p`` to ``R @ p``.
* Angles are in radians.
* Axis-angle is a 3-vector ``theta * axis`` (``axis`` a unit vector).
* Quaternions are ``(w, x, y, z)``, real part first.
* The 6D representation (Zhou et al., CVPR 2019) is the first two COLUMNS of
  the matrix, concatenated: ``d6 = [R[:, 0], R[:, 1]]``; decoding applies
  Gram-Schmidt to the two 3-vectors and completes the frame with a cross
  product. This is the layout of the DAD-3DNet release.

All functions accept any number of leading (batch) dimensions, written ``*``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..errors import InputError

__all__ = [
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "matrix_to_quaternion",
    "matrix_to_rotation_6d",
    "nearest_rotation",
    "quaternion_to_matrix",
    "rotation_6d_to_matrix",
    "rotation_angle_between",
    "rotation_frobenius_error",
    "rotation_x",
    "rotation_y",
    "rotation_z",
]


def _check_last(x: Tensor, dims: tuple[int, ...], name: str) -> None:
    if not isinstance(x, Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if tuple(x.shape[len(x.shape) - len(dims) :]) != dims or x.dim() < len(dims):
        want = "(*, " + ", ".join(str(d) for d in dims) + ")"
        raise InputError(f"{name} must have shape {want}, got {tuple(x.shape)}")


def rotation_6d_to_matrix(d6: Tensor) -> Tensor:
    """6D rotation representation to a rotation matrix (Gram-Schmidt).

    Args:
        d6: ``(*, 6)``, two 3-vectors ``a1 = d6[..., :3]``, ``a2 = d6[..., 3:]``
            that need not be orthonormal (they must not be parallel).

    Returns:
        ``(*, 3, 3)`` rotation matrices whose first column is ``a1 / |a1|`` and
        whose second column is the normalised part of ``a2`` orthogonal to it.
    """
    _check_last(d6, (6,), "d6")
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = torch.nn.functional.normalize(b2, dim=-1)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)


def matrix_to_rotation_6d(matrix: Tensor) -> Tensor:
    """Rotation matrix to the 6D representation (its first two columns).

    Args:
        matrix: ``(*, 3, 3)``.

    Returns:
        ``(*, 6)``; ``rotation_6d_to_matrix`` inverts it exactly for rotations.
    """
    _check_last(matrix, (3, 3), "matrix")
    return torch.cat((matrix[..., :, 0], matrix[..., :, 1]), dim=-1)


def nearest_rotation(matrix: Tensor) -> Tensor:
    """The rotation closest to ``matrix`` ``(*, 3, 3)`` in Frobenius norm (SVD, det +1).

    Of a sum of rotations this is their chordal mean.
    """
    _check_last(matrix, (3, 3), "matrix")
    U, _, Vh = torch.linalg.svd(matrix)
    d = torch.sign(torch.linalg.det(U @ Vh))
    D = torch.diag_embed(torch.stack((torch.ones_like(d), torch.ones_like(d), d), dim=-1))
    return U @ D @ Vh


def _skew(v: Tensor) -> Tensor:
    zero = torch.zeros_like(v[..., 0])
    x, y, z = v.unbind(-1)
    return torch.stack(
        (
            torch.stack((zero, -z, y), dim=-1),
            torch.stack((z, zero, -x), dim=-1),
            torch.stack((-y, x, zero), dim=-1),
        ),
        dim=-2,
    )


def axis_angle_to_matrix(axis_angle: Tensor) -> Tensor:
    """Axis-angle vectors to rotation matrices (Rodrigues' formula).

    Stable and differentiable at zero (Taylor expansions of the coefficients).

    Args:
        axis_angle: ``(*, 3)``, ``theta * unit_axis``, radians.

    Returns:
        ``(*, 3, 3)``.
    """
    _check_last(axis_angle, (3,), "axis_angle")
    theta2 = (axis_angle * axis_angle).sum(-1)
    small = theta2 < 1e-8
    safe2 = torch.where(small, torch.ones_like(theta2), theta2)
    theta = safe2.sqrt()
    # a = sin(t)/t, b = (1 - cos(t))/t^2, with series for small t
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / safe2)
    K = _skew(axis_angle)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    eye = eye.expand(K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_quaternion(matrix: Tensor) -> Tensor:
    """Rotation matrices to unit quaternions ``(w, x, y, z)`` with ``w >= 0``.

    Uses the numerically best of the four Shepperd candidates for each input.

    Args:
        matrix: ``(*, 3, 3)``.

    Returns:
        ``(*, 4)``.
    """
    _check_last(matrix, (3, 3), "matrix")
    m = matrix
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # 4 * q_i^2 for each component
    q_abs = torch.stack(
        (
            1.0 + m00 + m11 + m22,
            1.0 + m00 - m11 - m22,
            1.0 - m00 + m11 - m22,
            1.0 - m00 - m11 + m22,
        ),
        dim=-1,
    ).clamp_min(0.0)
    q_abs = q_abs.sqrt()
    d21 = m[..., 2, 1] - m[..., 1, 2]
    d02 = m[..., 0, 2] - m[..., 2, 0]
    d10 = m[..., 1, 0] - m[..., 0, 1]
    s21 = m[..., 2, 1] + m[..., 1, 2]
    s02 = m[..., 0, 2] + m[..., 2, 0]
    s10 = m[..., 1, 0] + m[..., 0, 1]
    # candidate rows, each proportional to the quaternion (scaled by 4 q_i)
    cands = torch.stack(
        (
            torch.stack((q_abs[..., 0] ** 2, d21, d02, d10), dim=-1),
            torch.stack((d21, q_abs[..., 1] ** 2, s10, s02), dim=-1),
            torch.stack((d02, s10, q_abs[..., 2] ** 2, s21), dim=-1),
            torch.stack((d10, s02, s21, q_abs[..., 3] ** 2), dim=-1),
        ),
        dim=-2,
    )
    denom = (2.0 * q_abs).clamp_min(0.1)[..., None]
    cands = cands / denom
    best = q_abs.argmax(dim=-1)
    idx = best[..., None, None].expand(*best.shape, 1, 4)
    q = torch.gather(cands, -2, idx).squeeze(-2)
    q = torch.nn.functional.normalize(q, dim=-1)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_matrix(quaternion: Tensor) -> Tensor:
    """Quaternions ``(w, x, y, z)`` (normalised here) to rotation matrices.

    Args:
        quaternion: ``(*, 4)``.

    Returns:
        ``(*, 3, 3)``.
    """
    _check_last(quaternion, (4,), "quaternion")
    q = torch.nn.functional.normalize(quaternion, dim=-1)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        (
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ),
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def matrix_to_axis_angle(matrix: Tensor) -> Tensor:
    """Rotation matrices to axis-angle vectors with angle in ``[0, pi]``.

    Accurate near 0 and near pi (goes through the quaternion).

    Args:
        matrix: ``(*, 3, 3)``.

    Returns:
        ``(*, 3)``.
    """
    q = matrix_to_quaternion(matrix)
    vec = q[..., 1:]
    sin_half = vec.norm(dim=-1)
    angle = 2.0 * torch.atan2(sin_half, q[..., 0])
    small = sin_half < 1e-7
    safe = torch.where(small, torch.ones_like(sin_half), sin_half)
    # angle / sin(angle/2) -> 2 as angle -> 0
    factor = torch.where(small, 2.0 + angle * angle / 12.0, angle / safe)
    return vec * factor[..., None]


def _axis_rotation(angle: Tensor, axis: int) -> Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == 0:
        rows = ((one, zero, zero), (zero, c, -s), (zero, s, c))
    elif axis == 1:
        rows = ((c, zero, s), (zero, one, zero), (-s, zero, c))
    else:
        rows = ((c, -s, zero), (s, c, zero), (zero, zero, one))
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def rotation_x(angle: Tensor) -> Tensor:
    """Right-handed rotation about +x by ``angle`` (radians): ``(*,)`` -> ``(*, 3, 3)``."""
    return _axis_rotation(angle, 0)


def rotation_y(angle: Tensor) -> Tensor:
    """Right-handed rotation about +y by ``angle`` (radians): ``(*,)`` -> ``(*, 3, 3)``."""
    return _axis_rotation(angle, 1)


def rotation_z(angle: Tensor) -> Tensor:
    """Right-handed rotation about +z by ``angle`` (radians): ``(*,)`` -> ``(*, 3, 3)``."""
    return _axis_rotation(angle, 2)


def rotation_angle_between(r1: Tensor, r2: Tensor) -> Tensor:
    """Geodesic angle (radians, in ``[0, pi]``) of ``r1 @ r2^T``.

    Uses ``atan2(|skew part| / 2, (trace - 1) / 2)``, accurate at 0 and at pi.

    Args:
        r1, r2: ``(*, 3, 3)``, broadcastable.

    Returns:
        ``(*,)``.
    """
    _check_last(r1, (3, 3), "r1")
    _check_last(r2, (3, 3), "r2")
    rel = r1 @ r2.transpose(-1, -2)
    cos = (rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0
    skew = torch.stack(
        (
            rel[..., 2, 1] - rel[..., 1, 2],
            rel[..., 0, 2] - rel[..., 2, 0],
            rel[..., 1, 0] - rel[..., 0, 1],
        ),
        dim=-1,
    )
    sin = skew.norm(dim=-1) / 2.0
    return torch.atan2(sin, cos)


def rotation_frobenius_error(r_pred: Tensor, r_gt: Tensor) -> Tensor:
    """The benchmark's pose error ``||I - r_pred @ r_gt^T||_F``.

    Equals ``2 * sqrt(2) * |sin(theta / 2)|`` for the angle ``theta`` between
    the two rotations, so it lies in ``[0, 2 * sqrt(2)]``.

    Args:
        r_pred, r_gt: ``(*, 3, 3)``.

    Returns:
        ``(*,)``.
    """
    _check_last(r_pred, (3, 3), "r_pred")
    _check_last(r_gt, (3, 3), "r_gt")
    eye = torch.eye(3, dtype=r_pred.dtype, device=r_pred.device)
    diff = eye - r_pred @ r_gt.transpose(-1, -2)
    return diff.flatten(-2).norm(dim=-1)
