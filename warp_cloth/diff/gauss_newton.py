"""Levenberg-Marquardt on log-parameters for ``wc.diff.fit(..., optimizer="lm")``: Gauss-Newton steps on residuals.

A depth or position loss is a sum of squares, ``loss = sum_i r_i^2`` (each residual
``r_i = sqrt(w_i) (surrogate_i - observed_i)``: a pixel's depth [m] at an observed return, or a
particle's coordinate [m]). Near a small-residual minimum ``2 J^T J`` (J = dr / d log p, residuals x
parameters) is the loss's Hessian, so a Gauss-Newton step crosses a narrow valley that a
gradient method zig-zags along (a depth fit whose dampings trade against ~1 % stiffness errors,
the Gauss-Newton matrix conditioned ~1e4). The step solves

    (J^T J + lam diag(J^T J)) dp = -J^T r

with the trust parameter ``lam`` tried at several values at once (the trial points run as worlds
of one batch); the best trial is taken if it lowers the loss, else ``lam`` grows and the step is
tried again. J comes from central differences of the residuals (forward runs only, no tape): the
2p points ``log p +- h e_k`` run as 2p worlds of one batch. An iteration is two batched forward
runs, 2p + len(trials) world-runs; there is no backward pass.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import ConfigurationError
from .losses import ChamferTerms, SquaredTerms
from .run import forward_steps

__all__ = ["JACOBIAN_STEP", "TRUST_TRIALS", "levenberg_marquardt", "residual_runner"]

JACOBIAN_STEP = 0.01
"""Central differences' half-step in log-parameter (1 %): large enough that a float32 run's rounding
(~1e-7 m at a metre) stays below the depth change it measures, small enough that the difference's
O(h^2) error is negligible."""
TRUST_TRIALS = (0.1, 1.0, 10.0)
"""The multiples of ``lam`` tried together in one batch at each iteration."""
_MAX_LOG_STEP = 1.0  # no step moves a parameter by more than a factor e (as L-BFGS's)
_LAM_START, _LAM_MAX = 1e-3, 1e10


def _solve(jtj: np.ndarray, jtr: np.ndarray, lam: float) -> np.ndarray:
    """dp for (J^T J + lam D) dp = -J^T r, D = diag(J^T J) (floored, so a field no residual sees stays put)."""
    d = np.diag(jtj)
    damped = jtj + lam * np.diag(np.maximum(d, 1e-12 * max(d.max(), 1e-300)))
    step = np.linalg.lstsq(damped, -jtr, rcond=None)[0]
    largest = np.abs(step).max()
    return step * (_MAX_LOG_STEP / largest) if largest > _MAX_LOG_STEP else step


def levenberg_marquardt(residuals, x0: np.ndarray, iterations: int, *, step: float = JACOBIAN_STEP,
                        trials: tuple = TRUST_TRIALS, on_iteration=None):
    """Minimise ``sum(residuals(x)**2)`` over one point x (p,) from ``x0``.

    residuals: ``points (K, p) -> (K, m)``, the residuals at K points at once (a batch of worlds);
        rows of a point that failed may hold NaN (that point then counts as no decrease).
    iterations: Jacobians taken (each one batch of 2p points, then batches of ``len(trials)`` trial
        steps until one lowers the loss or ``lam`` passes 1e10).
    step: the central differences' half-step h. on_iteration: called as ``on_iteration(k, loss, x)``
        with the start (k = 0) and after each iteration.
    Returns (x (p,), loss, batches of points evaluated).
    """
    x = np.asarray(x0, dtype=np.float64).copy()
    p = len(x)
    r = residuals(x[None])[0]
    loss, batches, lam = float(r @ r), 1, _LAM_START
    if on_iteration is not None:
        on_iteration(0, loss, x.copy())
    for k in range(1, iterations + 1):
        offsets = np.concatenate([np.eye(p), -np.eye(p)]) * step
        around = residuals(x[None] + offsets)
        batches += 1
        jacobian = ((around[:p] - around[p:]) / (2.0 * step)).T  # (m, p)
        if not np.all(np.isfinite(jacobian)):  # a neighbour failed (diverged): no step can be taken from here
            lam = _LAM_MAX
        jtj, jtr = np.nan_to_num(jacobian.T @ jacobian), np.nan_to_num(jacobian.T @ r)
        while lam < _LAM_MAX:
            points = np.stack([x + _solve(jtj, jtr, lam * t) for t in trials])
            tried = residuals(points)
            batches += 1
            losses = np.where(np.all(np.isfinite(tried), axis=1), np.sum(tried ** 2, axis=1), np.inf)
            best = int(np.argmin(losses))
            if losses[best] < loss:
                x, r, loss = points[best], tried[best], float(losses[best])
                lam = max(lam * trials[best] / 3.0, 1e-12)
                break
            lam *= 10.0 * max(trials)
        if on_iteration is not None:
            on_iteration(k, loss, x.copy())
        if lam >= _LAM_MAX:  # no step along any trust region lowers the loss: a minimum to float precision
            for rest in range(k + 1, iterations + 1):
                if on_iteration is not None:
                    on_iteration(rest, loss, x.copy())
            break
    return x, loss, batches


def residual_runner(problem, loss, steps: int):
    """``run() -> (W, m)``: the residuals of every world of ``problem`` for ``loss`` (one for all worlds), from a
    forward run of ``steps`` steps without a tape (``sum(row**2)`` is that world's loss value).

    Supports the losses whose terms are squared residuals: PositionLoss, KeypointLoss, DepthLoss,
    SilhouetteLoss and sums of them; ChamferLoss (its matching changes with the run) is refused.
    """
    W, n = problem.world_count, problem.world_particles
    by_step: dict = {}
    for w, scene in enumerate(problem.scenes):
        for term in loss.terms(scene.cloth, w * n, steps, problem.dt):
            if isinstance(term, ChamferTerms):
                raise ConfigurationError("optimizer='lm' fits squared residuals: ChamferLoss has none (its matching "
                                         "changes with the run); use DepthLoss, PositionLoss or optimizer='lbfgs'")
            by_step.setdefault(term.step, []).append((w, term))
    device = problem.device

    def residuals_at(step: int, x: wp.array, rows: list) -> None:
        host = None
        for w, term in by_step[step]:
            if isinstance(term, SquaredTerms):
                host = x.numpy() if host is None else host
                rows[w].append((np.sqrt(term.weight)[:, None] * (host[term.particle] - term.target)).reshape(-1))
            else:  # an image term (render_losses.RenderTerms)
                rows[w].append(term.residuals(x, device))

    def run() -> np.ndarray:
        x = wp.zeros(problem.count, dtype=wp.vec3, device=device)
        v = wp.zeros(problem.count, dtype=wp.vec3, device=device)
        problem.derive(x, v)
        rows = [[] for _ in range(W)]
        if 0 in by_step:
            residuals_at(0, x, rows)
        for t, x_t, _ in forward_steps(problem, x, v, steps):
            if t in by_step:
                residuals_at(t, x_t, rows)
        return np.stack([np.concatenate(row) for row in rows]).astype(np.float64)

    return run
