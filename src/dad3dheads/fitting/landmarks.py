"""Fitting the head model to 2D landmarks: shape, expression, jaw and a weak-perspective pose.

The camera is weak perspective in image pixels (``docs/conventions.md`` §4):
a model-space point ``v`` goes to ``p = s * (R (v + c))[:2] + t``, with ``R``
the vision-frame head rotation (``R = F`` for a frontal head,
``F = diag(1, -1, -1)``), ``c`` the rotation centre offset
(:data:`~dad3dheads.geometry.projection.MESH_OFFSET`, as DAD-3DNet decodes),
``s`` pixels per model unit and ``t`` the image pixel of the rotation centre.
Weak perspective is what a head crop shows: ``R`` is the head's rotation
relative to the ray through it (:mod:`dad3dheads.geometry.view`), which for a
photo of unknown focal length is the pose one can read from landmarks.

Unknowns per sample: ``R`` (axis-angle of ``F^T R``), ``log s``, ``t``, the first
``num_shape`` identity and ``num_expression`` expression coefficients and the
jaw's opening angle. Residuals: the weighted landmark errors in percent of
the landmark box size ``sqrt(w h)`` (so the weights of the priors do not
depend on the image's scale), plus Gaussian priors ``sqrt(w) * coefficient``
on shape and expression. Solved by Levenberg-Marquardt
(:func:`~dad3dheads.fitting.solver.levenberg_marquardt`) on all samples of a
batch at once, Jacobians by forward-mode autograd; coefficients are kept in
the model's valid ranges (:func:`~dad3dheads.headmodel.coefficient_bounds`)
by projection after every step. Initialisation: the affine camera that best
maps the mean head's landmarks to the targets, made orthonormal.

Only the vertices that carry the 68 landmarks are evaluated
(:class:`LandmarkModel`), exactly as the full layer would pose them with only
the jaw rotated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import InputError
from ..geometry.projection import GRAPHICS_TO_VISION
from ..geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from ..headmodel.assets import HeadAssets
from ..headmodel.bounds import coefficient_bounds
from ..headmodel.layer import HeadModelLayer
from ..headmodel.model import HeadModelData
from ..headmodel.posing import pose_vertices
from .points import PointBasis, PointSet, points_at, points_with_jacobian, skew
from .solver import Damping, levenberg_marquardt

__all__ = [
    "INNER_51",
    "JAW_17",
    "POSE_FIT_SHAPE",
    "LandmarkFit",
    "LandmarkModel",
    "fit_landmarks",
    "fitted_rotations",
    "landmark_box_size",
]

#: iBUG indices of the jaw line (0-16) and the 51 inner points (brows, nose, eyes, mouth)
JAW_17 = tuple(range(17))
INNER_51 = tuple(range(17, 68))


def landmark_box_size(points: Tensor, weights: Tensor | None = None) -> Tensor:
    """``sqrt(w h)`` of the box of ``(N, L, 2)`` points (those with weight > 0): ``(N,)``."""
    if weights is None:
        lo, hi = points.min(dim=1).values, points.max(dim=1).values
    else:
        big = torch.finfo(points.dtype).max
        m = (weights > 0)[..., None]
        lo = torch.where(m, points, big).min(dim=1).values
        hi = torch.where(m, points, -big).max(dim=1).values
    wh = (hi - lo).clamp_min(1e-6)
    return torch.sqrt(wh[:, 0] * wh[:, 1])


class LandmarkModel(nn.Module):
    """The head model's 68 landmarks as a function of shape, expression and jaw.

    Evaluates only the vertices of the landmarks' triangles: their blendshapes
    (and the jaw's pose correctives) and linear blend skinning with the jaw
    the only rotated joint, which is what :class:`HeadModelLayer` gives with
    zero global, neck and eye poses.

    Args:
        data: the head model; ``assets`` its topology (68 landmarks).
        num_shape, num_expression: the coefficients used (default: all).
    """

    def __init__(
        self,
        data: HeadModelData,
        assets: HeadAssets,
        num_shape: int | None = None,
        num_expression: int | None = None,
    ) -> None:
        super().__init__()
        layer = HeadModelLayer(
            data, num_shape=num_shape, num_expression=num_expression, dtype=torch.float64
        )
        if data.num_joints != 5:
            raise InputError(f"{data.name}: fitting needs FLAME's 5 joints, got {data.num_joints}")
        assets.check_model(data.num_vertices, data.name)
        idx, w = assets.landmarks_68.vertex_weights(np.asarray(assets.faces))
        ps = PointBasis(layer).at(idx, w)
        self.num_shape, self.num_expression = layer.num_shape, layer.num_expression
        S, E = self.num_shape, self.num_expression
        for f in fields(PointSet):  # buffers: they follow the module's .to()
            self.register_buffer(f.name, getattr(ps, f.name).clone())
        self.bounds = coefficient_bounds(data, S, E)
        self.name = data.name

    @property
    def points(self) -> PointSet:
        """The landmarks' :class:`~dad3dheads.fitting.points.PointSet` (the buffers)."""
        return PointSet(**{f.name: getattr(self, f.name) for f in fields(PointSet)})

    def forward(self, shape: Tensor, expression: Tensor, jaw: Tensor) -> Tensor:
        """``shape (B, S)``, ``expression (B, E)``, ``jaw (B, 3)`` axis-angle ->
        ``(B, 68, 3)`` model-space landmarks."""
        c = torch.cat([shape, expression], dim=-1)
        return points_at(self.points, c, axis_angle_to_matrix(jaw))


@dataclass
class LandmarkFit:
    """Result of :func:`fit_landmarks` for ``N`` samples (float64).

    Attributes:
        rotation: ``(N, 3, 3)`` vision-frame head rotation (relative to the
            viewing ray under weak perspective).
        scale: ``(N,)`` pixels per model unit; ``translation``: ``(N, 2)`` pixels.
        shape, expression: ``(N, S)``, ``(N, E)``; ``jaw``: ``(N, 3)`` axis-angle.
        landmarks: ``(N, 68, 2)`` the fitted model's landmarks, pixels.
        rms_px: ``(N,)`` weighted RMS landmark error, pixels.
        nme: ``(N,)`` weighted mean landmark error over the box size ``sqrt(w h)``.
    """

    rotation: Tensor
    scale: Tensor
    translation: Tensor
    shape: Tensor
    expression: Tensor
    jaw: Tensor
    landmarks: Tensor
    rms_px: Tensor
    nme: Tensor


def _affine_init(model_pts: Tensor, target: Tensor, w: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Weak-perspective ``(rvec, log s, t)`` from the weighted least-squares affine camera."""
    N = target.shape[0]
    X = torch.cat([model_pts, torch.ones_like(model_pts[..., :1])], dim=-1)  # (N, L, 4)
    Xw = X * w[..., None]
    A = torch.linalg.solve(
        Xw.transpose(1, 2) @ X + 1e-9 * torch.eye(4, dtype=X.dtype), Xw.transpose(1, 2) @ target
    ).transpose(1, 2)  # (N, 2, 4): p = A [X, 1]
    a1, a2 = A[:, 0, :3], A[:, 1, :3]
    n1, n2 = a1.norm(dim=-1), a2.norm(dim=-1)
    r1 = a1 / n1[:, None]
    r2 = a2 - (a2 * r1).sum(-1, keepdim=True) * r1
    r2 = r2 / r2.norm(dim=-1, keepdim=True)
    R = torch.stack([r1, r2, torch.linalg.cross(r1, r2)], dim=1)
    rvec = matrix_to_axis_angle(GRAPHICS_TO_VISION.to(R) @ R)  # R = F R_g
    return rvec, torch.log((n1 + n2) / 2), A[:, :, 3].reshape(N, 2)


def fit_landmarks(
    model: LandmarkModel,
    points: Tensor,
    weights: Tensor | None = None,
    *,
    shape_prior: float = 1.0,
    expression_prior: float = 4.0,
    iterations: int = 30,
    fit_shape: bool = True,
    fit_expression: bool = True,
    batch_size: int = 256,
) -> LandmarkFit:
    """Fit ``model`` to 2D landmarks (module docstring).

    Args:
        points: ``(N, 68, 2)`` target pixels (iBUG order).
        weights: ``(N, 68)`` per-point weights (0: absent), default 1.
        shape_prior, expression_prior: the priors' weights, in squared percent
            of the box size per squared coefficient (1: one standard deviation
            of identity costs as much as 1 % error on one point).
        iterations: Levenberg-Marquardt steps.
        fit_shape, fit_expression: also solve for identity / expression
            (otherwise they stay at zero: the mean head, neutral).
        batch_size: samples solved together.
    """
    points = torch.as_tensor(points, dtype=torch.float64)
    if points.dim() != 3 or points.shape[1:] != (68, 2):
        raise InputError(f"points must be (N, 68, 2), got {tuple(points.shape)}")
    N = points.shape[0]
    w = torch.ones(N, 68, dtype=torch.float64) if weights is None else torch.as_tensor(weights)
    w = w.to(torch.float64)
    if w.shape != (N, 68) or bool((w < 0).any()) or bool(((w > 0).sum(1) < 6).any()):
        raise InputError("weights must be (N, 68), non-negative, with at least 6 points each")
    if not bool(torch.isfinite(points[w > 0]).all()):
        raise InputError("points with a positive weight must be finite")
    parts = [
        _fit_chunk(
            model,
            points[i : i + batch_size],
            w[i : i + batch_size],
            shape_prior,
            expression_prior,
            iterations,
            fit_shape,
            fit_expression,
        )
        for i in range(0, N, batch_size)
    ]
    return LandmarkFit(
        **{k: torch.cat([getattr(p, k) for p in parts]) for k in LandmarkFit.__dataclass_fields__}
    )


def _project_with_jacobian(
    model: LandmarkModel, R: Tensor, log_s: Tensor, t: Tensor, c: Tensor, jaw: Tensor
) -> tuple[Tensor, Tensor]:
    """Pixels ``(N, 68, 2)`` and their Jacobian ``(N, 68, 2, 6 + K + 1)`` with respect to
    ``(delta (body-frame rotation, R <- R exp([delta])), log s, t, c, jaw angle)``."""
    N = c.shape[0]
    dt = c.dtype
    eye = torch.eye(3, dtype=dt)
    l, dl_dc, dl_dj = points_with_jacobian(model.points, c, jaw)
    u = pose_vertices(l)  # about the rotation centre
    X = pose_vertices(l, R)  # (N, 68, 3)
    s = torch.exp(log_s)[:, None, None]
    pix = s * X[..., :2] + t[:, None]
    # rotation: d X / d delta_i = R (e_i x u) = -R [u]x e_i
    dX_dd = -torch.einsum("nab,nlbc->nlac", R, skew(u))  # (N, 68, 3, 3)
    Jr = s[..., None] * dX_dd[:, :, :2]  # (N, 68, 2, 3)
    Js = (s * X[..., :2])[..., None]  # (N, 68, 2, 1)
    Jt = eye[:2, :2].expand(N, 68, 2, 2)
    Jc = s[..., None] * torch.einsum("nab,nklb->nlak", R[:, :2], dl_dc)  # (N, 68, 2, K)
    Jj = s * torch.einsum("nab,nlb->nla", R[:, :2], dl_dj)  # (N, 68, 2)
    return pix, torch.cat([Jr, Js, Jt, Jc, Jj[..., None]], dim=-1)


#: a batch's solve: every sample its own lam, clamped; all the iterations
_DAMPING = Damping(
    start=1e-3,
    shrink=0.3,
    grow=4.0,
    low=1e-7,
    high=1e7,
    diagonal=1e-6,
    ridge=1e-12,
    give_up=False,
    rtol=None,
    step_tol=None,
)


def _retract(bounds: tuple[Tensor, Tensor, float, float]) -> Callable[..., tuple]:
    """A step on ``(R, log s, t, c, jaw)``: the rotation on the manifold
    (``R exp([delta])``), coefficients and jaw clamped into ``bounds`` (``lo``, ``hi``,
    ``jaw_lo``, ``jaw_hi``)."""
    lo, hi, jaw_lo, jaw_hi = bounds

    def retract(state: tuple[Tensor, ...], step: Tensor) -> tuple[Tensor, ...]:
        R, log_s, t, c, jaw = state
        return (
            R @ axis_angle_to_matrix(step[:, :3]),
            log_s + step[:, 3],
            t + step[:, 4:6],
            torch.maximum(torch.minimum(c + step[:, 6:-1], hi), lo),
            (jaw + step[:, -1]).clamp(jaw_lo, jaw_hi),
        )

    return retract


def _fit_chunk(
    model: LandmarkModel,
    target: Tensor,
    w: Tensor,
    shape_prior: float,
    expression_prior: float,
    iterations: int,
    fit_shape: bool,
    fit_expression: bool,
) -> LandmarkFit:
    N = target.shape[0]
    S = model.num_shape if fit_shape else 0
    E = model.num_expression if fit_expression else 0
    dt = torch.float64
    b = model.bounds
    # coefficients solved for: the first S shape then the first E expression ones
    sel = torch.cat([torch.arange(S), model.num_shape + torch.arange(E)])
    K_all = model.num_shape + model.num_expression
    lo = torch.cat([torch.as_tensor(b.shape_low), torch.as_tensor(b.expression_low)])[sel]
    hi = torch.cat([torch.as_tensor(b.shape_high), torch.as_tensor(b.expression_high)])[sel]
    jaw_lo, jaw_hi = float(b.jaw_low[0]), float(b.jaw_high[0])
    prior = torch.cat([torch.full((S,), shape_prior**0.5), torch.full((E,), expression_prior**0.5)])
    prior = prior.to(dt)
    scale = (100.0 / landmark_box_size(target, w))[:, None, None] * torch.sqrt(w)[..., None]

    def full(coeffs: Tensor) -> Tensor:
        out = torch.zeros(coeffs.shape[0], K_all, dtype=dt)
        out[:, sel] = coeffs
        return out

    def evaluate(R: Tensor, log_s: Tensor, t: Tensor, c: Tensor, jaw: Tensor) -> tuple:
        pix, J = _project_with_jacobian(model, R, log_s, t, full(c), jaw)
        J = torch.cat([J[..., :6], J[..., 6:-1][..., sel], J[..., -1:]], dim=-1)
        r = ((pix - target) * scale).reshape(N, -1)
        Jr = (J * scale[..., None]).reshape(N, r.shape[1], -1)
        r = torch.cat([r, prior * c], dim=1)
        Jp = torch.zeros(N, len(sel), Jr.shape[-1], dtype=dt)
        Jp[:, :, 6 : 6 + len(sel)] = torch.diag(prior)
        return r, torch.cat([Jr, Jp], dim=1), pix

    with torch.no_grad():
        mean = model(
            torch.zeros(1, model.num_shape, dtype=dt),
            torch.zeros(1, model.num_expression, dtype=dt),
            torch.zeros(1, 3, dtype=dt),
        )[0]
    rvec, log_s, t = _affine_init(pose_vertices(mean).expand(N, 68, 3), target, w)
    R = GRAPHICS_TO_VISION.to(dt) @ axis_angle_to_matrix(rvec)
    c = torch.zeros(N, len(sel), dtype=dt)
    jaw = torch.zeros(N, dtype=dt)
    (R, log_s, t, c, jaw), _ = levenberg_marquardt(
        lambda state: evaluate(*state)[:2],
        _retract((lo, hi, jaw_lo, jaw_hi)),
        (R, log_s, t, c, jaw),
        iterations,
        _DAMPING,
    )
    _, _, fitted = evaluate(R, log_s, t, c, jaw)
    err = (fitted - target).norm(dim=-1)
    wsum = w.sum(1)
    coeffs = full(c)
    return LandmarkFit(
        rotation=R,
        scale=torch.exp(log_s),
        translation=t.clone(),
        shape=coeffs[:, : model.num_shape],
        expression=coeffs[:, model.num_shape :],
        jaw=torch.stack([jaw, torch.zeros_like(jaw), torch.zeros_like(jaw)], dim=1),
        landmarks=fitted,
        rms_px=torch.sqrt((w * err**2).sum(1) / wsum),
        nme=(w * err).sum(1) / wsum / landmark_box_size(target, w),
    )


#: shape components of the pseudo-pose fit (:func:`fitted_rotations`)
POSE_FIT_SHAPE = 40


def fitted_rotations(
    data: HeadModelData, assets: HeadAssets, points: Tensor, weights: Tensor | None = None
) -> Tensor:
    """Rotations ``(N, 3, 3)`` of the head model fitted to 2D landmarks ``(N, 68, 2)``:
    the pseudo pose of photos without pose labels, the reference of ``dad3d benchmark
    landmarks`` and the target of ``data.real_pose_weight`` alike."""
    model = LandmarkModel(data, assets, num_shape=min(POSE_FIT_SHAPE, data.num_shape))
    return fit_landmarks(model, points, weights).rotation
