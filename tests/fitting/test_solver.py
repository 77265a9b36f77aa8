"""One Levenberg-Marquardt for both fitters (issue 39): each fitter gives, to the bit, what
its own solver loop gave. The two loops as they were are copied here and run in the
solver's place on the same problems."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dad3dheads.fitting import HeadFitter, LandmarkModel, fit_landmarks
from dad3dheads.fitting import landmarks as landmarks_module
from dad3dheads.fitting.residuals import residuals
from dad3dheads.fitting.solver import Damping, levenberg_marquardt
from dad3dheads.geometry.rotations import axis_angle_to_matrix
from dad3dheads.headmodel import assets_from_model, load_head_model
from tests.fitting.test_fitter import H, W, pins_of, random_head
from tests.fitting.test_landmarks import _scene


def old_pin_solve(self, pr, start, iterations):
    """HeadFitter._solve before issue 39."""
    fit = start.copy()
    fit.shape[pr.K_shape :] = pr.prior.shape[pr.K_shape :]
    fit.expression[pr.K_expr :] = pr.prior.expression[pr.K_expr :]
    if not pr.jaw:
        fit.jaw = pr.prior.jaw
    if not pr.fit_focal:
        fit.focal = pr.prior.focal
    r, J = residuals(pr, fit, self.priors)
    cost = float(r @ r)
    lam = 1e-3
    steps = 0
    for steps in range(1, iterations + 1):  # noqa: B007
        JtJ = J.T @ J
        g = J.T @ r
        A = JtJ + lam * np.diag(np.diagonal(JtJ) + 1e-9)
        free = self._free(pr, fit, g)
        step = np.zeros_like(g)
        step[free] = np.linalg.solve(A[np.ix_(free, free)], -g[free])
        cand = self._step(pr, fit, step)
        r_new, J_new = residuals(pr, cand, self.priors)
        cost_new = float(r_new @ r_new)
        if cost_new < cost:
            done = cost - cost_new < 1e-7 * cost or np.abs(step).max() < 1e-9
            fit, r, J, cost = cand, r_new, J_new, cost_new
            lam = max(lam * 0.3, 1e-9)
            if done:
                break
        else:
            lam = lam * 4.0
            if lam > 1e8:
                break
    return fit, steps


def old_batch_solve(evaluate, state, bounds, iterations):
    """landmarks._levenberg_marquardt before issue 39."""
    R, log_s, t, c, jaw = state
    lo, hi, jaw_lo, jaw_hi = bounds
    N = R.shape[0]
    dt = R.dtype
    r, J, _ = evaluate(R, log_s, t, c, jaw)
    cost = (r**2).sum(-1)
    lam = torch.full((N,), 1e-3, dtype=dt)
    eye = torch.eye(J.shape[-1], dtype=dt)
    for _ in range(iterations):
        JtJ = J.transpose(1, 2) @ J
        g = (J.transpose(1, 2) @ r[..., None])[..., 0]
        diag = torch.diagonal(JtJ, dim1=1, dim2=2)
        A = JtJ + lam[:, None, None] * torch.diag_embed(diag + 1e-6)
        step = torch.linalg.solve(A + 1e-12 * eye, -g[..., None])[..., 0]
        R_new = R @ axis_angle_to_matrix(step[:, :3])
        s_new = log_s + step[:, 3]
        t_new = t + step[:, 4:6]
        c_new = torch.maximum(torch.minimum(c + step[:, 6:-1], hi), lo)
        jaw_new = (jaw + step[:, -1]).clamp(jaw_lo, jaw_hi)
        r_new, J_new, _ = evaluate(R_new, s_new, t_new, c_new, jaw_new)
        cost_new = (r_new**2).sum(-1)
        ok = cost_new < cost

        def pick(new, old, ok=ok):
            return torch.where(ok.view(-1, *([1] * (new.dim() - 1))), new, old)

        R, log_s, t, c, jaw = (
            pick(a, b)
            for a, b in ((R_new, R), (s_new, log_s), (t_new, t), (c_new, c), (jaw_new, jaw))
        )
        r, J, cost = pick(r_new, r), pick(J_new, J), pick(cost_new, cost)
        lam = torch.where(ok, lam * 0.3, lam * 4.0).clamp(1e-7, 1e7)
    return R, log_s, t, c, jaw


@pytest.fixture(scope="module")
def model():
    data = load_head_model("open")
    return data, assets_from_model(data)


def same_fit(a, b) -> bool:
    return all(
        np.array_equal(getattr(a.fit, k), getattr(b.fit, k))
        for k in ("rotation", "translation", "shape", "expression", "jaw", "focal")
    ) and (a.iterations, a.stage) == (b.iterations, b.stage)


@pytest.mark.parametrize("seed", [0, 3])
def test_the_pin_fitter_gives_its_old_solvers_fits(model, monkeypatch, seed):
    fitter = HeadFitter(*model)
    truth = random_head(fitter, seed)
    cases = [  # cold with the rigid stage first, few pins (rigid only), warm, the focal
        dict(pins=pins_of(fitter, truth, 40, seed, noise=1.0)),
        dict(pins=pins_of(fitter, truth, 3, seed)),
        dict(pins=pins_of(fitter, truth, 12, seed, noise=2.0), init=truth),
        dict(pins=pins_of(fitter, truth, 30, seed), fit_focal=True),
        dict(landmarks=fitter.landmarks_68(truth) + 1.5),
    ]
    new = [fitter.fit(W, H, **kw) for kw in cases]
    monkeypatch.setattr(HeadFitter, "_solve", old_pin_solve)
    old = [fitter.fit(W, H, **kw) for kw in cases]
    for a, b in zip(new, old, strict=True):
        assert same_fit(a, b)
    assert {r.stage for r in new} == {"rigid", "full"}


def test_the_landmark_fitter_gives_its_old_solvers_fits(model, monkeypatch):
    data, assets = model
    lmodel = LandmarkModel(data, assets, num_shape=30)
    *_, pts = _scene(data, assets, n=10, seed=3)
    pts = pts + torch.randn(pts.shape, generator=torch.Generator().manual_seed(2), dtype=pts.dtype)
    w = torch.ones(10, 68, dtype=torch.float64)
    w[::3, :17] = 0.25
    new = fit_landmarks(lmodel, pts, w, iterations=20)

    def adapter(evaluate, retract, state, iterations, damping):
        b = lmodel.bounds  # the bounds _fit_chunk gives the retraction (all coefficients)
        lo = torch.cat([torch.as_tensor(b.shape_low), torch.as_tensor(b.expression_low)])
        hi = torch.cat([torch.as_tensor(b.shape_high), torch.as_tensor(b.expression_high)])
        bounds = (lo, hi, float(b.jaw_low[0]), float(b.jaw_high[0]))

        def evaluate3(*s):
            return (*evaluate(s), None)

        return old_batch_solve(evaluate3, state, bounds, iterations), iterations

    monkeypatch.setattr(landmarks_module, "levenberg_marquardt", adapter)
    old = fit_landmarks(lmodel, pts, w, iterations=20)
    for k in ("rotation", "scale", "translation", "shape", "expression", "jaw", "landmarks"):
        assert torch.equal(getattr(new, k), getattr(old, k)), k


def test_a_batch_stops_when_every_problem_has_converged():
    """The stopping rule on a batch: a linear least-squares problem per sample is solved
    in one damped step or a few, and the solver stops before the step limit."""
    g = torch.Generator().manual_seed(0)
    A = torch.randn(4, 10, 3, generator=g, dtype=torch.float64)
    b = torch.randn(4, 10, generator=g, dtype=torch.float64)

    def evaluate(state):
        (x,) = state
        return (A @ x[..., None])[..., 0] - b, A

    x0 = (torch.zeros(4, 3, dtype=torch.float64),)
    damping = Damping(ridge=0.0, give_up=False, rtol=1e-12, step_tol=1e-12)
    (x,), steps = levenberg_marquardt(evaluate, lambda s, step: (s[0] + step,), x0, 100, damping)
    expected = torch.linalg.lstsq(A, b[..., None]).solution[..., 0]
    torch.testing.assert_close(x, expected)
    assert steps < 100


def test_the_landmark_models_points_are_its_old_formula(model):
    """LandmarkModel.forward before issue 39, on a jaw turned about any axis."""
    data, assets = model
    m = LandmarkModel(data, assets, num_shape=20)
    g = torch.Generator().manual_seed(9)
    dt = torch.float64
    shape = torch.randn(5, 20, generator=g, dtype=dt)
    expr = torch.randn(5, m.num_expression, generator=g, dtype=dt) * 0.3
    jaw = torch.randn(5, 3, generator=g, dtype=dt) * 0.2
    c = torch.cat([shape, expr], dim=-1)
    Rj = axis_angle_to_matrix(jaw)
    eye = torch.eye(3, dtype=dt)
    feat = (Rj - eye).reshape(-1, 9)
    P = m.P0 + torch.einsum("bk,klc->blc", c, m.Pd) + torch.einsum("bk,klc->blc", feat, m.Pj)
    Q = m.Q0 + torch.einsum("bk,klc->blc", c, m.Qd) + torch.einsum("bk,klc->blc", feat, m.Qj)
    j = m.jaw_joint_template + c @ m.jaw_joint_dirs
    moved = ((eye - Rj) @ j[..., None])[..., 0]
    old = P + Q @ Rj.transpose(1, 2) + m.omega[None, :, None] * moved[:, None]
    assert torch.equal(m(shape, expr, jaw), old)
