"""Fitting the head model to pins and 2D landmarks under a pinhole camera.

Unknowns (:class:`~dad3dheads.fitting.camera.HeadFit`): the head rotation
``R`` (updated as ``R exp([delta])``), the anchor's translation ``t``, optionally
the focal length (as ``log f``), the first shape and expression coefficients
and the jaw's opening angle. Residuals, in percent of the face's projected size
``s`` (so the priors weigh the same at any image scale):

* each target point (pin or visible landmark): ``sqrt(w) (pixel - target) 100 / s``;
* Gaussian priors: ``sqrt(shape_prior) (c - c_p)`` on shape (the model's PCA
  units), ``sqrt(expression_prior) (c - c_p)`` on expression, ``sqrt(jaw_prior)
  (jaw - jaw_p)``, ``sqrt(rotation_prior) log(R_p^T R)`` on rotation,
  ``sqrt(depth_prior) log(t_z / t_z,p)`` on depth and ``sqrt(focal_prior) log(f /
  f_p)`` on the focal, all about a prior (a pre-annotation's fit, or the mean head,
  frontal, filling the image: its coefficients zero).

A weight of 1 on a prior costs as much as a 1 % error on one point: with a
dozen pins the pins decide, with one or two the priors keep the head whole.
The coefficients freed grow with the number of targets ``n``: none below
:data:`MIN_DEFORM_POINTS` (a rigid fit: 1 pin moves the head, 3 turn it),
then ``4 (n - 5)`` shape and ``2 (n - 5)`` expression coefficients up to the
fitter's limits, and the jaw. A coefficient not freed keeps the prior's value
(a pre-annotation's face stays the face it found until pins free it: a pin on
the prior's own pixel leaves the head where it was). Solved by Levenberg-Marquardt
(:func:`~dad3dheads.fitting.solver.levenberg_marquardt`) with the analytic
Jacobian of :func:`~dad3dheads.fitting.points.points_with_jacobian`, warm
started from the previous fit when given (a new pin costs a few steps);
coefficients are kept inside the model's bounds by projection after every step.

The optimum depends on the pins, landmarks and prior only, never on the warm
start (which only changes how many steps it takes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from threadpoolctl import ThreadpoolController

from ..errors import InputError
from ..geometry.projection import FLIP
from ..headmodel.assets import HeadAssets
from ..headmodel.bounds import coefficient_bounds
from ..headmodel.layer import HeadModelLayer
from ..headmodel.model import HeadModelData
from ..headmodel.posing import pose_vertices
from .camera import HeadFit, default_focal
from .mesh_points import MeshPoints, VertexBasis
from .pins import Pin, pin_corners
from .points import PointBasis
from .residuals import Problem, pixels, residuals
from .solver import Damping, levenberg_marquardt

__all__ = ["MIN_DEFORM_POINTS", "FitResult", "HeadFitter"]

#: targets needed before shape, expression and jaw are fitted (fewer: rigid only)
MIN_DEFORM_POINTS = 6
#: one image's solve: stops when a step no longer pays, or when lam passes 1e8
_DAMPING = Damping(
    start=1e-3, shrink=0.3, grow=4.0, low=1e-9, high=1e8, diagonal=1e-9, rtol=1e-7, step_tol=1e-9
)
_BLAS = ThreadpoolController()


@dataclass
class FitResult:
    """A fit and how well it meets its targets.

    Attributes:
        fit: the head and camera.
        residuals_px: ``(P,)`` distance from each pin's fitted pixel to its target
            (the pins first, then the landmarks given, in order).
        points_px: ``(P, 2)`` the fitted pixels of those points.
        rms_px: the weighted RMS of ``residuals_px`` (0 with no target).
        iterations: Levenberg-Marquardt steps taken; ``stage``: ``"none"`` (no
            target: the start pose), ``"rigid"`` or ``"full"``.
        num_shape, num_expression: the coefficients that were free.
    """

    fit: HeadFit
    residuals_px: np.ndarray
    points_px: np.ndarray
    rms_px: float
    iterations: int
    stage: str
    num_shape: int
    num_expression: int


class HeadFitter:
    """Fits a head model to pins and landmarks (module docstring).

    Args:
        data, assets: the head model and its topology (68 landmarks needed for
            landmark targets and for the face size).
        num_shape, num_expression: the most coefficients of each fitted (default
            50 and 30, or all the model has if fewer).
        shape_prior, expression_prior, jaw_prior, rotation_prior, depth_prior,
            focal_prior: the priors' weights (module docstring).
    """

    def __init__(
        self,
        data: HeadModelData,
        assets: HeadAssets,
        *,
        num_shape: int | None = None,
        num_expression: int | None = None,
        shape_prior: float = 1.0,
        expression_prior: float = 4.0,
        jaw_prior: float = 25.0,
        rotation_prior: float = 4.0,
        depth_prior: float = 4.0,
        focal_prior: float = 4.0,
    ) -> None:
        assets.check_model(data.num_vertices, data.name)
        self.name = data.name
        self.layer = HeadModelLayer(data, dtype=torch.float64)
        self._basis = VertexBasis(PointBasis(self.layer))
        self.model_shape, self.model_expression = data.num_shape, data.num_expression
        for value, name in ((num_shape, "num_shape"), (num_expression, "num_expression")):
            if value is not None and value < 0:
                raise InputError(f"{name} must be >= 0, got {value}")
        self.num_shape = min(50 if num_shape is None else num_shape, data.num_shape)
        self.num_expression = min(
            30 if num_expression is None else num_expression, data.num_expression
        )
        self.priors = {
            "shape": shape_prior,
            "expression": expression_prior,
            "jaw": jaw_prior,
            "rotation": rotation_prior,
            "depth": depth_prior,
            "focal": focal_prior,
        }
        if any(not (v >= 0) for v in self.priors.values()):
            raise InputError(f"prior weights must be >= 0, got {self.priors}")
        b = coefficient_bounds(data, data.num_shape, data.num_expression)
        self._lo = np.concatenate([b.shape_low, b.expression_low])
        self._hi = np.concatenate([b.shape_high, b.expression_high])
        self._jaw = (float(b.jaw_low[0]), float(b.jaw_high[0]))
        self.assets = assets
        self.faces = np.asarray(assets.faces, np.int64)
        self.landmark_corners = assets.landmarks_68.vertex_weights(self.faces)
        with torch.no_grad():
            mean68 = self.layer(batch_size=1).vertices[0].numpy()
        lm = (mean68[self.landmark_corners[0]] * self.landmark_corners[1][..., None]).sum(1)
        lo, hi = lm[:, :2].min(0), lm[:, :2].max(0)
        #: the mean face's landmark box size ``sqrt(w h)`` and centre (model metres)
        self.face_size = float(np.sqrt(np.prod(hi - lo)))
        self.face_centre = np.concatenate([(lo + hi) / 2, [lm[:, 2].mean()]])

    # ------------------------------------------------------------------ poses
    def initial(
        self,
        width: int,
        height: int,
        *,
        focal: float | None = None,
        box: Sequence[float] | None = None,
    ) -> HeadFit:
        """The mean head, frontal, its face box on ``box`` (``x, y, w, h`` pixels) or,
        without one, centred and 40 % of the image's shorter side."""
        if width < 1 or height < 1:
            raise InputError(f"image size must be positive, got {width}x{height}")
        f = default_focal(width, height) if focal is None else float(focal)
        if box is None:
            cx, cy, size = width / 2, height / 2, 0.4 * min(width, height)
        else:
            x, y, w, h = (float(v) for v in box)
            if not (w > 0 and h > 0):
                raise InputError(f"box must have a positive size, got {list(box)}")
            cx, cy, size = x + w / 2, y + h / 2, float(np.sqrt(w * h))
        z = f * self.face_size / size
        R = FLIP.copy()
        anchor = pose_vertices(self.face_centre, R)  # face centre, posed
        ray = np.array([(cx - width / 2) / f, (cy - height / 2) / f, 1.0])
        t = ray * (z + anchor[2]) - anchor
        return HeadFit(
            width=int(width),
            height=int(height),
            rotation=R,
            translation=t,
            focal=f,
            shape=np.zeros(self.model_shape),
            expression=np.zeros(self.model_expression),
        )

    # ------------------------------------------------------------------ meshes
    def mesh(self, fit: HeadFit) -> np.ndarray:
        """``(V, 3)`` the fitted head in model space (shape, expression and jaw applied)."""
        with torch.no_grad():
            out = self.layer(
                shape=torch.as_tensor(fit.shape)[None],
                expression=torch.as_tensor(fit.expression)[None],
                jaw_pose=torch.tensor([[fit.jaw, 0.0, 0.0]], dtype=torch.float64),
            )
        return out.vertices[0].numpy()

    def landmarks_68(self, fit: HeadFit, mesh: np.ndarray | None = None) -> np.ndarray:
        """``(68, 2)`` the fitted head's landmarks in image pixels."""
        v = self.mesh(fit) if mesh is None else mesh
        idx, w = self.landmark_corners
        return fit.project((v[idx] * w[..., None]).sum(1))[0]

    def camera_vertices(self, fit: HeadFit, mesh: np.ndarray | None = None) -> np.ndarray:
        """``(V, 3)`` the mesh in the vision camera frame (metres)."""
        v = self.mesh(fit) if mesh is None else mesh
        return pose_vertices(v, fit.rotation, fit.translation)

    def graphics_vertices(self, fit: HeadFit, mesh: np.ndarray | None = None) -> np.ndarray:
        """``(V, 3)`` the mesh in the graphics camera frame (``MV`` space): the OBJ's."""
        return self.camera_vertices(fit, mesh) @ FLIP.T

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        width: int,
        height: int,
        pins: Sequence[Pin] = (),
        landmarks: np.ndarray | None = None,
        visibility: np.ndarray | None = None,
        *,
        init: HeadFit | None = None,
        prior: HeadFit | None = None,
        fit_focal: bool = False,
        max_iterations: int | None = None,
    ) -> FitResult:
        """Fit to ``pins`` and/or ``landmarks`` (``(68, 2)`` pixels, iBUG order; ``visibility``
        ``(68,)`` weights, 0 for a missing point).

        Args:
            init: the warm start (the previous fit); default the prior.
            prior: the pose the priors pull toward; default :meth:`initial`.
            fit_focal: also fit the focal length (otherwise the prior's).
            max_iterations: Levenberg-Marquardt steps (default 12 warm, 40 cold).
        """
        with _BLAS.limit(limits=1, user_api="blas"):  # threads only slow these tiny solves
            return self._fit(
                width, height, pins, landmarks, visibility, init, prior, fit_focal, max_iterations
            )

    def _fit(
        self,
        width: int,
        height: int,
        pins: Sequence[Pin],
        landmarks: np.ndarray | None,
        visibility: np.ndarray | None,
        init: HeadFit | None,
        prior: HeadFit | None,
        fit_focal: bool,
        max_iterations: int | None,
    ) -> FitResult:
        prior = self.initial(width, height) if prior is None else prior
        if (prior.width, prior.height) != (width, height):
            raise InputError(
                f"the prior is for a {prior.width}x{prior.height} image, not {width}x{height}"
            )
        problem = self._problem(width, height, pins, landmarks, visibility, prior, fit_focal)
        n = int((problem.sqrt_w > 0).sum())
        start = (prior if init is None else init).copy()
        if n == 0:
            return self._result(problem, start, 0, "none")
        if init is None and n >= MIN_DEFORM_POINTS:  # cold: place the rigid head first
            held = np.r_[prior.shape[: problem.K_shape], prior.expression[: problem.K_expr]]
            points = problem.points.rigid(held)  # the prior's face, placed
            rigid = replace(problem, points=points, K_shape=0, K_expr=0, jaw=False)
            start, _ = self._solve(rigid, start, 15)
        iterations = max_iterations or (40 if init is None else 12)
        fit, steps = self._solve(problem, start, iterations)
        return self._result(problem, fit, steps, "full" if problem.jaw else "rigid")

    def _problem(
        self,
        width: int,
        height: int,
        pins: Sequence[Pin],
        landmarks: np.ndarray | None,
        visibility: np.ndarray | None,
        prior: HeadFit,
        fit_focal: bool,
    ) -> Problem:
        idx, bary = pin_corners(pins, self.faces)
        target = np.asarray([[p.x, p.y] for p in pins], np.float64).reshape(-1, 2)
        w = np.asarray([p.weight for p in pins], np.float64)
        if landmarks is not None:
            lm = np.asarray(landmarks, np.float64)
            vis = np.ones(68) if visibility is None else np.asarray(visibility, np.float64)
            if lm.shape != (68, 2) or vis.shape != (68,) or (vis < 0).any():
                raise InputError(
                    f"landmarks must be (68, 2) with (68,) non-negative visibility, got "
                    f"{lm.shape} and {vis.shape}"
                )
            if not np.isfinite(lm[vis > 0]).all():
                raise InputError("visible landmarks must be finite")
            idx = np.concatenate([idx, self.landmark_corners[0]])
            bary = np.concatenate([bary, self.landmark_corners[1]])
            target = np.concatenate([target, np.where(vis[:, None] > 0, lm, 0.0)])
            w = np.concatenate([w, vis])
        n = int((w > 0).sum())
        extra = max(0, n - MIN_DEFORM_POINTS + 1)
        K_shape = min(self.num_shape, 4 * extra)
        K_expr = min(self.num_expression, 2 * extra)
        sel = np.r_[np.arange(K_shape), self.model_shape + np.arange(K_expr)]
        unit = 100.0 * prior.translation[2] / (prior.focal * self.face_size)
        held = np.concatenate([prior.shape, prior.expression])
        return Problem(
            points=MeshPoints.take(self._basis, idx, bary, sel, held),
            target=target,
            sqrt_w=np.sqrt(w),
            prior=prior,
            unit=float(unit),
            fit_focal=fit_focal,
            K_shape=K_shape,
            K_expr=K_expr,
            jaw=n >= MIN_DEFORM_POINTS,
        )

    def _step(self, pr: Problem, fit: HeadFit, step: np.ndarray) -> HeadFit:
        """``fit`` moved by the unknowns' ``step`` (order: delta, t, [log f], coefficients,
        [jaw]), the coefficients and jaw clamped into the model's bounds."""
        new = fit.copy()
        new.rotation = fit.rotation @ Rotation.from_rotvec(step[:3]).as_matrix()
        new.translation = fit.translation + step[3:6]
        new.translation[2] = max(new.translation[2], 1e-3)
        i = 6
        if pr.fit_focal:
            new.focal = float(fit.focal * np.exp(np.clip(step[i], -1.0, 1.0)))
            i += 1
        S, E = pr.K_shape, pr.K_expr
        ms = self.model_shape
        new.shape[:S] = np.clip(fit.shape[:S] + step[i : i + S], self._lo[:S], self._hi[:S])
        new.expression[:E] = np.clip(
            fit.expression[:E] + step[i + S : i + S + E],
            self._lo[ms : ms + E],
            self._hi[ms : ms + E],
        )
        if pr.jaw:
            new.jaw = float(np.clip(fit.jaw + step[i + S + E], *self._jaw))
        return new

    def _free(self, pr: Problem, fit: HeadFit, g: np.ndarray) -> np.ndarray:
        """The unknowns a step may move: not a coefficient (or the jaw) held at a bound
        by a gradient pushing it out (projected Newton; otherwise the clamped steps
        stall)."""
        S, E = pr.K_shape, pr.K_expr
        ms = self.model_shape
        i = 6 + int(pr.fit_focal)
        value = np.r_[fit.shape[:S], fit.expression[:E], [fit.jaw] if pr.jaw else []]
        lo = np.r_[self._lo[:S], self._lo[ms : ms + E], [self._jaw[0]] if pr.jaw else []]
        hi = np.r_[self._hi[:S], self._hi[ms : ms + E], [self._jaw[1]] if pr.jaw else []]
        gc = g[i:]
        held = ((value <= lo + 1e-12) & (gc > 0)) | ((value >= hi - 1e-12) & (gc < 0))
        return np.r_[np.ones(i, bool), ~held]

    def _solve(self, pr: Problem, start: HeadFit, iterations: int) -> tuple[HeadFit, int]:
        fit = start.copy()
        # coefficients this stage does not free are the prior's: the optimum must not
        # depend on what a previous fit with more pins had found
        fit.shape[pr.K_shape :] = pr.prior.shape[pr.K_shape :]
        fit.expression[pr.K_expr :] = pr.prior.expression[pr.K_expr :]
        if not pr.jaw:
            fit.jaw = pr.prior.jaw
        if not pr.fit_focal:
            fit.focal = pr.prior.focal
        return levenberg_marquardt(
            lambda f: residuals(pr, f, self.priors),
            lambda f, step: self._step(pr, f, step),
            fit,
            iterations,
            _DAMPING,
            free=lambda f, g: self._free(pr, f, g),
        )

    def _result(self, pr: Problem, fit: HeadFit, steps: int, stage: str) -> FitResult:
        pix, _ = pixels(pr, fit, jacobian=False)
        err = np.linalg.norm(pix - pr.target, axis=-1)
        w = pr.sqrt_w**2
        rms = float(np.sqrt((w * err**2).sum() / w.sum())) if w.sum() > 0 else 0.0
        return FitResult(
            fit=fit,
            residuals_px=err,
            points_px=pix,
            rms_px=rms,
            iterations=steps,
            stage=stage,
            num_shape=pr.K_shape,
            num_expression=pr.K_expr,
        )
