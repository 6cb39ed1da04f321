"""Fit positive scalar parameters (material fields, ground friction) to a loss by Adam, L-BFGS or
Levenberg-Marquardt on their logarithms.

Adam and L-BFGS: several starts run as worlds of one batch, one forward and one backward pass per
iteration serve them all, and the best is returned. Each iteration is one ``value_and_grad`` run on
a Problem built once (parameters are reassigned in place, gradients zeroed). Levenberg-Marquardt
(gauss_newton.py): forward runs only, the Jacobian's 2p central-difference points as worlds of one
batch; several starts run one after another.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import check_choice, check_int, check_number
from ..errors import ConfigurationError
from .gauss_newton import TRUST_TRIALS, levenberg_marquardt, residual_runner
from .lbfgs import minimise
from .loss_plan import LossPlan
from .problem import MATERIAL_FIELDS
from .run import _DEFAULT_ITERATIONS, _run_and_differentiate, _setup, _steps

__all__ = ["FITTABLE", "OPTIMIZERS", "FitResult", "fit"]

OPTIMIZERS = ("adam", "lbfgs", "lm")

FITTABLE = (*MATERIAL_FIELDS, "ground_friction")
"""The parameters ``fit`` can fit: positive scalars, fitted as logarithms."""


@dataclass
class FitResult:
    """What ``fit`` found: ``values`` (name -> value) of the best start, its ``loss``, every start's path.

    history: per iteration, (loss per start (S,), values per start {name: (S,)}), before that iteration's step
    (Levenberg-Marquardt: the start's, then each iteration's accepted point).
    world_runs: forward runs of one world made (Adam, L-BFGS: each with a backward pass; Levenberg-Marquardt:
    forward only, the Jacobians' and trial steps' worlds), the cost in simulated runs of ``duration``.
    """

    values: dict
    loss: float
    start: int
    iterations: int
    history: list = field(default_factory=list)
    world_runs: int = 0


def _starts(start) -> tuple:
    starts = [start] if isinstance(start, dict) else list(start) if isinstance(start, (list, tuple)) else None
    if not starts or not all(isinstance(s, dict) and s for s in starts):
        raise ConfigurationError(f"start must be a dict {{name: value}} or a non-empty list of them, got {start!r}")
    names = list(starts[0])
    for s in starts:
        if list(s) != names:
            raise ConfigurationError(f"every start must name the same parameters in the same order: {names}")
        for name, value in s.items():
            if name not in FITTABLE:
                raise ConfigurationError(f"start names {name!r}, which fit cannot fit; choose from "
                                         f"{', '.join(FITTABLE)}")
            check_number(f"start[{name!r}]", value, low=0.0, low_open=True)
    return names, np.log(np.array([[s[n] for n in names] for s in starts], dtype=np.float64))


def fit(scene, loss, start, *, duration: float, dt: float, iterations: int = 100, learning_rate: float = 0.05,
        strain_limit: float | None = 0.1, strain_limit_iterations: int = _DEFAULT_ITERATIONS, device=None,
        checkpoint_every: int | None = None, initial_velocities=None, initial_positions=None,
        on_iteration=None, optimizer: str = "adam") -> FitResult:
    """Minimise ``loss`` of a run of ``scene`` over the parameters named in ``start``.

    Args:
        scene: the Scene (one world); every start runs as its own world of a batch.
        loss: a ``wc.diff`` loss (e.g. PositionLoss of observed positions over several times).
        start: {name: value} or a list of them (several starts); names from ``FITTABLE``.
        iterations: Adam steps; learning_rate: the first step size in log-parameter (0.05 ~ 5 % per step),
            decaying geometrically to a tenth of it at the last step (so the path settles).
        duration, dt, strain_limit, strain_limit_iterations, device, checkpoint_every, initial_velocities:
            as ``value_and_grad``.
        initial_positions: (n, 3) [m] the run starts from (default the scene's; rest lengths stay the scene's).
        on_iteration: called as ``on_iteration(iteration, losses (S,))`` after each run (a progress bar).
        optimizer: "adam" (above) or "lbfgs" (warp_cloth/diff/lbfgs.py: per start, Armijo backtracking;
            ``iterations`` counts runs, the first step changes a log-parameter by at most ``learning_rate``;
            the values returned are the best each start reached) or "lm" (warp_cloth/diff/gauss_newton.py:
            Levenberg-Marquardt on the loss's residuals, forward runs only; ``iterations`` counts Jacobians,
            each 2p + 3 world-runs for p parameters; ``learning_rate`` is not used; each start in turn;
            the loss must be a sum of squares: not ChamferLoss).
    """
    names, log_values = _starts(start)
    optimizer = check_choice("optimizer", optimizer, OPTIMIZERS)
    iterations = check_int("iterations", iterations, low=1)
    rate = check_number("learning_rate", learning_rate, low=0.0, low_open=True)
    steps = _steps(duration, dt)
    count = len(log_values)

    def make_problem(worlds: int):
        velocities = None if initial_velocities is None else np.tile(np.reshape(initial_velocities, (-1, 3)),
                                                                     (worlds, 1))
        _, made = _setup([scene] * worlds, dt, "symplectic_euler", strain_limit, strain_limit_iterations, device,
                         velocities, duration=duration)
        if initial_positions is not None:
            positions = np.asarray(initial_positions, dtype=np.float32).reshape(-1, 3)
            made.parameters["initial_positions"].assign(np.tile(positions, (worlds, 1)))
        return made

    if optimizer == "lm":
        return _fit_lm(make_problem, loss, names, log_values, steps, iterations, on_iteration)
    problem = make_problem(count)
    plan = LossPlan(loss, problem, steps)
    history = []

    def evaluate(logs):
        values = np.exp(logs)
        for j, name in enumerate(names):
            problem.set_value(name, values[:, j])
        problem.zero_gradients()
        losses = _run_and_differentiate(problem, plan, steps, checkpoint_every)
        history.append((losses.copy(), {name: values[:, j].copy() for j, name in enumerate(names)}))
        if on_iteration is not None:
            on_iteration(len(history) - 1, losses)
        grads = problem.gradients(names, world_axis=True)
        return losses, np.stack([grads[name] for name in names], axis=1) * values  # d loss / d log(value)

    if optimizer == "lbfgs":
        best_logs, best_losses = minimise(evaluate, log_values, iterations, rate)
        best = int(np.argmin(best_losses))
        return FitResult(values={name: float(np.exp(best_logs[best, j])) for j, name in enumerate(names)},
                         loss=float(best_losses[best]), start=best, iterations=iterations, history=history,
                         world_runs=len(history) * count)
    moment, second = np.zeros_like(log_values), np.zeros_like(log_values)
    beta1, beta2, eps = 0.9, 0.999, 1e-12
    losses = None
    for iteration in range(iterations + 1):
        losses, gradient = evaluate(log_values)
        if iteration == iterations:
            break
        moment = beta1 * moment + (1.0 - beta1) * gradient
        second = beta2 * second + (1.0 - beta2) * gradient ** 2
        t = iteration + 1
        rate_now = rate * 0.1 ** (iteration / max(iterations - 1, 1))
        step = rate_now * (moment / (1.0 - beta1 ** t)) / (np.sqrt(second / (1.0 - beta2 ** t)) + eps)
        log_values = log_values - step
    best = int(np.argmin(losses))
    final = history[-1][1]
    return FitResult(values={name: float(final[name][best]) for name in names}, loss=float(losses[best]),
                     start=best, iterations=iterations, history=history, world_runs=len(history) * count)


def _fit_lm(make_problem, loss, names: list, log_values: np.ndarray, steps: int, iterations: int,
            on_iteration) -> FitResult:
    """Levenberg-Marquardt from each start in turn (gauss_newton.py), on a Problem of 2p worlds (the Jacobian's
    points) and one of len(TRUST_TRIALS) (the trial steps, and a single point)."""
    problems = {}
    runs = [0]

    def residuals(points):
        W = len(TRUST_TRIALS) if len(points) <= len(TRUST_TRIALS) else 2 * len(names)
        if W not in problems:
            problems[W] = make_problem(W)
            problems[W] = (problems[W], residual_runner(problems[W], loss, steps))
        problem, run = problems[W]
        out = []
        for a in range(0, len(points), W):  # a batch of W worlds; a short one padded with its last point
            chunk = points[a:a + W]
            values = np.exp(np.concatenate([chunk, np.repeat(chunk[-1:], W - len(chunk), axis=0)]))
            for j, name in enumerate(names):
                problem.set_value(name, values[:, j])
            out.append(run()[:len(chunk)])
            runs[0] += W
        return np.concatenate(out)

    paths = []  # per start: [(loss, logs)] per iteration
    for s, start in enumerate(log_values):
        path, last = [], s == len(log_values) - 1

        def record(k, value, logs, path=path, last=last):
            path.append((value, logs))
            if last and on_iteration is not None:  # (the last start's progress; the earlier ones are done)
                on_iteration(k, np.array([p[min(k, len(p) - 1)][0] for p in [*paths, path]]))

        levenberg_marquardt(residuals, start, iterations, on_iteration=record)
        paths.append(path)
    history = [(np.array([p[k][0] for p in paths]),
                {name: np.array([np.exp(p[k][1][j]) for p in paths]) for j, name in enumerate(names)})
               for k in range(iterations + 1)]
    finals = [p[-1] for p in paths]
    best = int(np.argmin([f[0] for f in finals]))
    return FitResult(values={name: float(np.exp(finals[best][1][j])) for j, name in enumerate(names)},
                     loss=float(finals[best][0]), start=best, iterations=iterations, history=history,
                     world_runs=runs[0])
