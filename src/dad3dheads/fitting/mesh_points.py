"""One image's mesh points and their derivatives in numpy, for the pin fitter's speed.

:class:`~dad3dheads.fitting.points.PointBasis` in torch serves batched fits;
one annotation's re-fit is a few dozen points and a few steps, where numpy's
per-call cost is a fraction of torch's. :class:`VertexBasis` lays the head
model's arrays out per vertex (taking a pin's corners is a contiguous
gather) and :class:`MeshPoints` evaluates the formulas of
:func:`~dad3dheads.fitting.points.points_with_jacobian` for one sample.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from ..headmodel.posing import jaw_skinning
from .points import PointBasis

__all__ = ["MeshPoints", "VertexBasis", "right_jacobian_inverse", "skew3"]


def skew3(v: np.ndarray) -> np.ndarray:
    """``(P, 3)`` -> ``(P, 3, 3)`` cross-product matrices."""
    out = np.zeros((*v.shape, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


_EX_SKEW = skew3(np.array([[1.0, 0.0, 0.0]]))[0]


def right_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """``d log(A exp([delta])) / d delta`` at ``delta = 0`` for ``log A = phi``: how the
    rotation prior's residual moves with the solver's rotation step."""
    theta = float(np.linalg.norm(phi))
    K = skew3(phi[None])[0]
    if theta < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 12.0
    c = 1.0 / theta**2 - (1.0 + np.cos(theta)) / (2.0 * theta * np.sin(theta))
    return np.eye(3) + 0.5 * K + c * K @ K


class VertexBasis:
    """:class:`~dad3dheads.fitting.points.PointBasis`'s arrays per vertex, in numpy: taking
    a few vertices' rows is then a contiguous gather."""

    def __init__(self, basis: PointBasis) -> None:
        V = basis.num_vertices
        self.jaw_weights = basis.jaw_weights.numpy()
        self.template = basis.template.reshape(3, V).T.numpy().copy()  # (V, 3)
        K = basis.coefficient_dirs.shape[0]
        self.dirs = basis.coefficient_dirs.reshape(K, 3, V).permute(2, 1, 0).contiguous().numpy()
        self.jaw_dirs = basis.jaw_dirs.reshape(9, 3, V).permute(2, 1, 0).contiguous().numpy()
        self.jaw_joint_template = basis.jaw_joint_template.numpy()
        self.jaw_joint_dirs = basis.jaw_joint_dirs.numpy()


@dataclass
class MeshPoints:
    """A :class:`~dad3dheads.fitting.points.PointSet` with only the free coefficients'
    rows, in numpy: one sample's points and derivatives at numpy speed (the same
    formulas as :func:`~dad3dheads.fitting.points.points_with_jacobian`)."""

    P0: np.ndarray
    Q0: np.ndarray
    Pd: np.ndarray  # (K, P, 3)
    Qd: np.ndarray
    Pj: np.ndarray  # (9, P * 3)
    Qj: np.ndarray
    omega: np.ndarray  # (P, 1)
    jt: np.ndarray  # (3,)
    jd: np.ndarray  # (K, 3)

    @classmethod
    def take(
        cls,
        basis: VertexBasis,
        corners: np.ndarray,
        bary: np.ndarray,
        sel: np.ndarray,
        held: np.ndarray | None = None,
    ) -> MeshPoints:
        """The points ``sum_k bary[:, k] vertex[corners[:, k]]`` with the coefficient rows
        ``sel`` (shape then expression, the model's numbering) free; ``held`` (every
        coefficient's value, that numbering) fixes the rows not in ``sel`` at their values
        (default zero)."""
        P = len(corners)
        a = basis.jaw_weights[corners]  # (P, 3)
        wP, wQ = (1 - a) * bary, a * bary

        def mix(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            # c: (P, 3 corners, ...) -> the two corner-weighted sums (P, ...)
            return np.einsum("pc,pc...->p...", wP, c), np.einsum("pc,pc...->p...", wQ, c)

        P0, Q0 = mix(basis.template[corners])  # (P, 3)
        Pd, Qd = mix(basis.dirs[corners][..., sel])  # (P, 3, K)
        Pj, Qj = mix(basis.jaw_dirs[corners])  # (P, 3, 9)
        jt = basis.jaw_joint_template
        if held is not None:
            fixed = np.asarray(held, np.float64).copy()
            fixed[sel] = 0.0
            nz = np.flatnonzero(fixed)
            if nz.size:
                oP, oQ = mix(basis.dirs[corners][..., nz] @ fixed[nz])  # (P, 3)
                P0, Q0 = P0 + oP, Q0 + oQ
                jt = jt + fixed[nz] @ basis.jaw_joint_dirs[nz]
        return cls(
            P0=P0,
            Q0=Q0,
            Pd=np.ascontiguousarray(Pd.transpose(2, 0, 1)),
            Qd=np.ascontiguousarray(Qd.transpose(2, 0, 1)),
            Pj=np.ascontiguousarray(Pj.transpose(2, 0, 1).reshape(9, P * 3)),
            Qj=np.ascontiguousarray(Qj.transpose(2, 0, 1).reshape(9, P * 3)),
            omega=wQ.sum(1)[:, None],
            jt=jt,
            jd=basis.jaw_joint_dirs[sel],
        )

    def rigid(self, c: np.ndarray | None = None) -> MeshPoints:
        """The same points with no free coefficient: the free ones held at ``c`` (default
        zero)."""
        if c is None or not np.any(c):
            return replace(self, Pd=self.Pd[:0], Qd=self.Qd[:0], jd=self.jd[:0])
        c = np.asarray(c, np.float64)
        return replace(
            self,
            P0=self.P0 + np.tensordot(c, self.Pd, 1),
            Q0=self.Q0 + np.tensordot(c, self.Qd, 1),
            jt=self.jt + c @ self.jd,
            Pd=self.Pd[:0],
            Qd=self.Qd[:0],
            jd=self.jd[:0],
        )

    def evaluate(self, c: np.ndarray, jaw: float) -> tuple[np.ndarray, ...]:
        """``l (P, 3)``, ``dl/dc (K, P, 3)``, ``dl/djaw (P, 3)`` (``docs`` of points.py)."""
        Rj = Rotation.from_rotvec([jaw, 0.0, 0.0]).as_matrix()
        dRj = Rj @ _EX_SKEW
        eye = np.eye(3)
        feat, dfeat = (Rj - eye).ravel(), dRj.ravel()
        shape = self.P0.shape
        P = self.P0 + np.tensordot(c, self.Pd, 1) + (feat @ self.Pj).reshape(shape)
        Q = self.Q0 + np.tensordot(c, self.Qd, 1) + (feat @ self.Qj).reshape(shape)
        j = self.jt + c @ self.jd
        l = jaw_skinning(P, Q, self.omega, j, Rj)
        dl_dc = self.Pd + self.Qd @ Rj.T + self.omega[None] * (self.jd @ (eye - Rj).T)[:, None]
        dl_dj = (
            (dfeat @ self.Pj).reshape(shape)
            + (dfeat @ self.Qj).reshape(shape) @ Rj.T
            + Q @ dRj.T
            - self.omega * (dRj @ j)
        )
        return l, dl_dc, dl_dj
