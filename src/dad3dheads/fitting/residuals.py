"""The pin fit's residuals and their Jacobian (the model of :mod:`.fitter`'s docstring).

Unknowns, in this order: the rotation step ``delta`` (``R <- R exp([delta])``), the
translation ``t``, ``log f`` when the focal is fitted, the free shape then expression
coefficients, and the jaw angle once it is free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..headmodel.posing import pose_vertices
from .camera import HeadFit
from .mesh_points import MeshPoints, right_jacobian_inverse, skew3

__all__ = ["Problem", "pixels", "residuals"]


@dataclass
class Problem:
    """One fit's fixed data: targets, their points on the mesh, the prior and scales."""

    points: MeshPoints
    target: np.ndarray  # (P, 2)
    sqrt_w: np.ndarray  # (P,)
    prior: HeadFit
    unit: float  # 100 / projected face size (pixels -> percent)
    fit_focal: bool
    K_shape: int
    K_expr: int
    jaw: bool


def pixels(pr: Problem, fit: HeadFit, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """The problem's points in pixels ``(P, 2)`` and, if asked, their Jacobian
    ``(P, 2, unknowns)`` (the module docstring's order)."""
    S, E = pr.K_shape, pr.K_expr
    c = np.concatenate([fit.shape[:S], fit.expression[:E]])
    l, dl_dc, dl_dj = pr.points.evaluate(c, fit.jaw)
    R = fit.rotation
    X = pose_vertices(l, R, fit.translation)
    z = X[:, 2:3]
    centre = np.asarray(fit.principal)
    pix = fit.focal * X[:, :2] / z + centre
    if not jacobian:
        return pix, None
    P = X.shape[0]
    dp_dX = np.zeros((P, 2, 3))
    dp_dX[:, 0, 0] = dp_dX[:, 1, 1] = fit.focal / z[:, 0]
    dp_dX[:, :, 2] = -fit.focal * X[:, :2] / z**2
    dX_dd = -R @ skew3(pose_vertices(l))  # (P, 3, 3), about the centre: R <- R exp([delta])
    blocks = [dp_dX @ dX_dd, dp_dX]
    if pr.fit_focal:
        blocks.append((pix - centre)[..., None])
    if S + E:
        dX_dc = (dl_dc @ R.T).transpose(1, 2, 0)  # (P, 3, K)
        blocks.append(dp_dX @ dX_dc)
    if pr.jaw:
        blocks.append(dp_dX @ (dl_dj @ R.T)[..., None])
    return pix, np.concatenate(blocks, axis=-1)


def residuals(
    pr: Problem, fit: HeadFit, priors: dict[str, float], jacobian: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """The residual vector (module docstring) and its Jacobian."""
    pix, J = pixels(pr, fit, jacobian)
    scale = (pr.unit * pr.sqrt_w)[:, None]
    pri = {k: np.sqrt(v) for k, v in priors.items()}
    S, E = pr.K_shape, pr.K_expr
    w_c = np.r_[np.full(S, pri["shape"]), np.full(E, pri["expression"])]
    rot = Rotation.from_matrix(pr.prior.rotation.T @ fit.rotation).as_rotvec()
    parts = [
        ((pix - pr.target) * scale).ravel(),
        pri["rotation"] * rot,
        [pri["depth"] * np.log(fit.translation[2] / pr.prior.translation[2])],
        [pri["focal"] * np.log(fit.focal / pr.prior.focal)] if pr.fit_focal else [],
        w_c
        * (
            np.concatenate([fit.shape[:S], fit.expression[:E]])
            - np.concatenate([pr.prior.shape[:S], pr.prior.expression[:E]])
        ),
        [pri["jaw"] * (fit.jaw - pr.prior.jaw)] if pr.jaw else [],
    ]
    r = np.concatenate([np.asarray(p, np.float64).ravel() for p in parts])
    if J is None:
        return r, None
    n_data = pix.size
    Jall = np.zeros((r.size, J.shape[-1]))
    Jall[:n_data] = (J * scale[..., None]).reshape(n_data, -1)
    Jall[n_data : n_data + 3, :3] = pri["rotation"] * right_jacobian_inverse(rot)
    Jall[n_data + 3, 5] = pri["depth"] / fit.translation[2]
    row, col = n_data + 4, 6
    if pr.fit_focal:
        Jall[row, col] = pri["focal"]
        row, col = row + 1, col + 1
    k = S + E
    Jall[row : row + k, col : col + k] = np.diag(w_c)
    if pr.jaw:
        Jall[row + k, col + k] = pri["jaw"]
    return r, Jall
