"""Points on the head mesh as affine functions of the coefficients, for fast fitting.

A point on the mesh is a barycentric sum of one triangle's corners (a vertex is
the sum ``1 * v + 0 * v + 0 * v``). With every joint but the jaw at rest,
FLAME's linear blend skinning moves each vertex as
``v' = (1 - a) v + a (Rj (v - j) + j)``, ``a`` the vertex's jaw weight, ``Rj``
the jaw rotation and ``j`` the jaw joint. A point is then

``l = P + Rj Q + omega (I - Rj) j``

with ``P = sum b (1 - a) v``, ``Q = sum b a v`` and ``omega = sum b a`` over its
corners (weights ``b``), and ``P``, ``Q``, ``j`` are affine in the shape and
expression coefficients and in the jaw's pose correctives (``Rj - I``).
:class:`PointBasis` holds the head model's arrays once; :meth:`PointBasis.at`
takes out the few rows a set of points needs (microseconds), so a fit touches
only its points, never the whole mesh; :func:`points_with_jacobian` evaluates
them with their derivatives.

This is exactly what :class:`~dad3dheads.headmodel.HeadModelLayer` gives at
those points with zero global, neck and eye poses and the jaw rotated about x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..errors import InputError
from ..geometry.rotations import axis_angle_to_matrix
from ..headmodel.layer import HeadModelLayer
from ..headmodel.posing import jaw_skinning

__all__ = ["JAW_JOINT", "PointBasis", "PointSet", "points_at", "points_with_jacobian", "skew"]

JAW_JOINT = 2  # FLAME joint order: global, neck, jaw, left eye, right eye


@dataclass
class PointSet:
    """``P`` points of the mesh, affine in the coefficients (module docstring).

    ``K = S + E`` coefficients (shape then expression). Shapes: ``P0``, ``Q0``
    ``(P, 3)``; ``Pd``, ``Qd`` ``(K, P, 3)``; ``Pj``, ``Qj`` ``(9, P, 3)`` (the jaw's
    pose correctives); ``omega`` ``(P,)``; ``jaw_joint_template`` ``(3,)``;
    ``jaw_joint_dirs`` ``(K, 3)``.
    """

    P0: Tensor
    Q0: Tensor
    Pd: Tensor
    Qd: Tensor
    Pj: Tensor
    Qj: Tensor
    omega: Tensor
    jaw_joint_template: Tensor
    jaw_joint_dirs: Tensor


class PointBasis:
    """A head-model layer's arrays, ready to take out any set of mesh points.

    Args:
        layer: a float64 :class:`HeadModelLayer` with FLAME's 5 joints.
    """

    def __init__(self, layer: HeadModelLayer) -> None:
        if layer.num_joints != 5:
            raise InputError(f"fitting needs FLAME's 5 joints, got {layer.num_joints}")
        self.num_vertices = V = layer.num_vertices
        self.num_shape, self.num_expression = S, E = layer.num_shape, layer.num_expression
        self.jaw_weights = layer.lbs_weights_t[JAW_JOINT]  # (V,)
        self.template = layer.v_template.reshape(1, -1)  # (1, 3V) planar
        self.coefficient_dirs = layer.blend_dirs[: S + E]
        start = S + E + 9 * (JAW_JOINT - 1)  # the jaw's 9 pose-corrective features
        self.jaw_dirs = layer.blend_dirs[start : start + 9]
        self.jaw_joint_template = layer.joint_template.reshape(-1, 3)[JAW_JOINT].clone()
        self.jaw_joint_dirs = layer.joint_dirs.reshape(S + E, -1, 3)[:, JAW_JOINT].clone()
        self._V = V

    def at(self, corners: np.ndarray | Tensor, bary: np.ndarray | Tensor) -> PointSet:
        """The points ``sum_k bary[:, k] * vertex[corners[:, k]]``: ``corners`` ``(P, 3)``
        vertex indices, ``bary`` ``(P, 3)`` weights."""
        flat = torch.as_tensor(np.asarray(corners).ravel(), dtype=torch.long)
        if flat.numel() and (int(flat.min()) < 0 or int(flat.max()) >= self._V):
            raise InputError(f"vertex indices must be in [0, {self._V}), got {flat.tolist()}")
        P = flat.numel() // 3
        b = torch.as_tensor(np.asarray(bary), dtype=torch.float64).reshape(P, 3)
        a = self.jaw_weights[flat].reshape(P, 3)
        V = self._V
        cols = torch.cat([flat, flat + V, flat + 2 * V])

        def split(rows: Tensor) -> tuple[Tensor, Tensor]:
            # (K, 3V) planar -> (K, P, 3 corners, 3 xyz), then weighted by corner
            c = rows[:, cols].reshape(-1, 3, P, 3).permute(0, 2, 3, 1)
            return (
                ((1 - a) * b)[None, :, :, None].mul(c).sum(2),
                (a * b)[None, :, :, None].mul(c).sum(2),
            )

        P0, Q0 = split(self.template)
        Pd, Qd = split(self.coefficient_dirs)
        Pj, Qj = split(self.jaw_dirs)
        return PointSet(
            P0=P0[0].clone(),
            Q0=Q0[0].clone(),
            Pd=Pd,
            Qd=Qd,
            Pj=Pj.clone(),
            Qj=Qj.clone(),
            omega=(a * b).sum(1),
            jaw_joint_template=self.jaw_joint_template,
            jaw_joint_dirs=self.jaw_joint_dirs,
        )


def skew(v: Tensor) -> Tensor:
    """``(*, 3)`` -> ``(*, 3, 3)`` cross-product matrices."""
    z = torch.zeros_like(v[..., 0])
    x, y, w = v.unbind(-1)
    return torch.stack([z, -w, y, w, z, -x, -y, x, z], dim=-1).reshape(*v.shape, 3)


def _parts(ps: PointSet, c: Tensor, jaw_rotation: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``P``, ``Q`` ``(N, P, 3)`` and the jaw joint ``(N, 3)`` of the module docstring for
    the first ``K`` coefficients ``c`` ``(N, K)`` and the jaw rotations ``(N, 3, 3)``."""
    N, K = c.shape
    eye = torch.eye(3, dtype=c.dtype, device=c.device)
    feat = (jaw_rotation - eye).reshape(N, 9)  # the jaw's pose-corrective features
    P = ps.P0 + torch.einsum("nk,klc->nlc", c, ps.Pd[:K]) + torch.einsum("nk,klc->nlc", feat, ps.Pj)
    Q = ps.Q0 + torch.einsum("nk,klc->nlc", c, ps.Qd[:K]) + torch.einsum("nk,klc->nlc", feat, ps.Qj)
    return P, Q, ps.jaw_joint_template + c @ ps.jaw_joint_dirs[:K]


def points_at(ps: PointSet, c: Tensor, jaw_rotation: Tensor) -> Tensor:
    """``(N, P, 3)`` model-space points for the first ``K`` coefficients ``c`` ``(N, K)``
    and any jaw rotation ``(N, 3, 3)``."""
    P, Q, j = _parts(ps, c, jaw_rotation)
    return jaw_skinning(P, Q, ps.omega[None, :, None], j, jaw_rotation)


def points_with_jacobian(ps: PointSet, c: Tensor, jaw: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Model-space points and their derivatives for ``N`` samples.

    Args:
        ps: the points.
        c: ``(N, K)`` the first ``K`` coefficients of the set's (the rest zero).
        jaw: ``(N,)`` the jaw's opening angle (rotation about x), radians.

    Returns:
        ``l (N, P, 3)``, ``dl/dc (N, K, P, 3)``, ``dl/djaw (N, P, 3)``.
    """
    N, K = c.shape
    dt = c.dtype
    eye = torch.eye(3, dtype=dt)
    ex = torch.tensor([1.0, 0.0, 0.0], dtype=dt)
    Rj = axis_angle_to_matrix(jaw[:, None] * ex)  # (N, 3, 3) about x
    dRj = Rj @ skew(ex)  # d Rj / d angle
    Pd, Qd = ps.Pd[:K], ps.Qd[:K]
    P, Q, j = _parts(ps, c, Rj)
    jd = ps.jaw_joint_dirs[:K]
    omega = ps.omega[None, :, None]
    l = jaw_skinning(P, Q, omega, j, Rj)
    dl_dc = (
        Pd[None]
        + torch.einsum("klc,ndc->nkld", Qd, Rj)
        + omega[None] * torch.einsum("nab,kb->nka", eye - Rj, jd)[:, :, None, :]
    )
    dfeat = dRj.reshape(N, 9)
    dl_dj = (
        torch.einsum("nk,klc->nlc", dfeat, ps.Pj)
        + torch.einsum("nk,klc->nlc", dfeat, ps.Qj) @ Rj.transpose(1, 2)
        + Q @ dRj.transpose(1, 2)
        - omega * (dRj @ j[..., None])[:, None, :, 0]
    )
    return l, dl_dc, dl_dj
