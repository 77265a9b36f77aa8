"""Levenberg-Marquardt: the one solver of both fitters.

The pin fitter (:mod:`.fitter`) solves one image's problem in numpy, the landmark
fitter (:mod:`.landmarks`) a batch of problems in torch; each gives the residual
vector with its Jacobian (:data:`Evaluate`) and how a step moves its unknowns
(:data:`Retract`: a rotation updated on the manifold, coefficients clamped into
their bounds), and :func:`levenberg_marquardt` does the rest:

* the damped normal equations ``(J^T J + lam (diag(J^T J) + d) + e I) step = -J^T r``;
* a step is kept only where it lowers the cost ``|r|^2`` (per problem in a batch),
  after which ``lam`` shrinks, otherwise it grows (:class:`Damping`);
* for one problem, optionally only the unknowns ``free`` says may move (projected
  Newton at the bounds), and a stop once the steps no longer pay.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

__all__ = ["Damping", "Evaluate", "Retract", "levenberg_marquardt"]

#: the state's residual vector ``(M,)`` and Jacobian ``(M, K)`` in numpy (a batch:
#: ``(N, M)``, ``(N, M, K)`` tensors)
Evaluate = Callable[[Any], tuple[Any, Any]]
#: the state moved by a step ``(K,)`` (a batch: ``(N, K)``); a batch's state is a tuple
#: of tensors, each with the batch first
Retract = Callable[[Any, Any], Any]


@dataclass(frozen=True)
class Damping:
    """The damping and stopping rules.

    Attributes:
        start: the first ``lam``.
        shrink, grow: ``lam``'s factor after a step that lowers the cost, and after one
            that does not.
        low, high: ``lam``'s bounds. One problem with ``give_up`` stops once ``lam``
            passes ``high``; otherwise ``lam`` is clamped to them.
        diagonal: added to ``diag(J^T J)`` before it is scaled by ``lam`` (an unknown
            no residual moves still gets a damped step).
        ridge: added to the whole diagonal of the system.
        give_up: see ``low, high``.
        rtol, step_tol: one problem stops after a kept step that lowered the cost by
            less than ``rtol`` of it or moved no unknown by more than ``step_tol``
            (``None``: never); a batch once every problem has had such a step.
    """

    start: float = 1e-3
    shrink: float = 0.3
    grow: float = 4.0
    low: float = 1e-9
    high: float = 1e8
    diagonal: float = 1e-9
    ridge: float = 0.0
    give_up: bool = True
    rtol: float | None = 1e-7
    step_tol: float | None = 1e-9


def _transpose(m: Any) -> Any:
    return m.transpose(-1, -2) if isinstance(m, Tensor) else np.swapaxes(m, -1, -2)


def _matvec(m: Any, x: Any) -> Any:
    if isinstance(x, np.ndarray) and x.ndim == 1:
        return m @ x
    return (m @ x[..., None])[..., 0]


def _sum_squares(r: Any) -> Any:
    return (r**2).sum(-1) if isinstance(r, Tensor) else float(r @ r)


def _diag(m: Any) -> Any:
    if isinstance(m, Tensor):
        return torch.diagonal(m, dim1=-2, dim2=-1)
    return np.diagonal(m)


def _diag_matrix(d: Any) -> Any:
    return torch.diag_embed(d) if isinstance(d, Tensor) else np.diag(d)


def _solve(A: Any, b: Any, free: np.ndarray | None) -> Any:
    if isinstance(A, Tensor):
        if free is not None:
            raise ValueError("free unknowns are for one problem in numpy")
        return torch.linalg.solve(A, b[..., None])[..., 0]
    if free is None:
        return np.linalg.solve(A, b)
    step = np.zeros_like(b)
    step[free] = np.linalg.solve(A[np.ix_(free, free)], b[free])
    return step


def _pick(ok: Tensor, new: Any, old: Any) -> Any:
    return torch.where(ok.view(-1, *([1] * (new.dim() - 1))), new, old)


def levenberg_marquardt(
    evaluate: Evaluate,
    retract: Retract,
    state: Any,
    iterations: int,
    damping: Damping = Damping(),
    free: Callable[[Any, Any], np.ndarray] | None = None,
) -> tuple[Any, int]:
    """Minimise ``|r(state)|^2`` from ``state`` (module docstring).

    Args:
        evaluate: the residuals and Jacobian of a state: numpy ``(M,)``, ``(M, K)`` for
            one problem, torch ``(N, M)``, ``(N, M, K)`` for a batch of ``N``.
        retract: a state moved by a step.
        iterations: the most steps.
        damping: the damping and stopping rules.
        free: one problem only: ``free(state, gradient)`` -> ``(K,)`` bool, the unknowns
            this step may move (the others stay).

    Returns:
        The state reached and the number of steps tried.
    """
    d = damping
    r, J = evaluate(state)
    batched = isinstance(r, Tensor)
    if batched and r.dim() != 2:
        raise ValueError(f"a batch's residuals must be (N, M), got {tuple(r.shape)}")
    cost = _sum_squares(r)
    lam: Any = torch.full((r.shape[0],), d.start, dtype=r.dtype) if batched else d.start
    done: Any = torch.zeros(r.shape[0], dtype=torch.bool) if batched else None
    steps = 0
    for steps in range(1, iterations + 1):  # noqa: B007 (steps is returned)
        Jt = _transpose(J)
        JtJ = Jt @ J
        g = _matvec(Jt, r)
        scale = lam[:, None, None] if batched else lam
        A = JtJ + scale * _diag_matrix(_diag(JtJ) + d.diagonal)
        if d.ridge:
            eye = torch.eye(A.shape[-1], dtype=A.dtype) if isinstance(A, Tensor) else np.eye(len(A))
            A = A + d.ridge * eye
        step = _solve(A, -g, None if free is None else free(state, g))
        cand = retract(state, step)
        r_new, J_new = evaluate(cand)
        cost_new = _sum_squares(r_new)
        ok = cost_new < cost
        small = []
        if d.rtol is not None:
            small.append(cost - cost_new < d.rtol * cost)
        if d.step_tol is not None:
            biggest = step.abs().amax(-1) if batched else np.abs(step).max()
            small.append(biggest < d.step_tol)
        if batched:
            state = tuple(_pick(ok, a, b) for a, b in zip(cand, state, strict=True))
            r, J, cost = _pick(ok, r_new, r), _pick(ok, J_new, J), _pick(ok, cost_new, cost)
            lam = torch.where(ok, lam * d.shrink, lam * d.grow).clamp(d.low, d.high)
            if small:
                done = done | (ok & torch.stack(small).any(0))
                if bool(done.all()):
                    break
        elif ok:
            state, r, J, cost = cand, r_new, J_new, cost_new
            lam = max(lam * d.shrink, d.low)
            if any(small):
                break
        else:
            lam = lam * d.grow
            if d.give_up and lam > d.high:
                break
            lam = min(lam, d.high)
    return state, steps
