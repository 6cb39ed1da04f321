"""Fit positive scalar parameters (material fields, ground friction) to a loss by Adam or L-BFGS on their logarithms.

Several starts run as worlds of one batch: one forward and one backward pass per iteration serve
them all, and the best is returned. Each iteration is one ``value_and_grad`` run on a Problem
built once (parameters are reassigned in place, gradients zeroed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import check_choice, check_int, check_number
from ..errors import ConfigurationError
from .lbfgs import minimise
from .loss_plan import LossPlan
from .problem import MATERIAL_FIELDS
from .run import _DEFAULT_ITERATIONS, _run_and_differentiate, _setup, _steps

__all__ = ["FITTABLE", "OPTIMIZERS", "FitResult", "fit"]

OPTIMIZERS = ("adam", "lbfgs")

FITTABLE = (*MATERIAL_FIELDS, "ground_friction")
"""The parameters ``fit`` can fit: positive scalars, fitted as logarithms."""


@dataclass
class FitResult:
    """What ``fit`` found: ``values`` (name -> value) of the best start, its ``loss``, every start's path.

    history: per iteration, (loss per start (S,), values per start {name: (S,)}), before that iteration's step.
    """

    values: dict
    loss: float
    start: int
    iterations: int
    history: list = field(default_factory=list)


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
            the values returned are the best each start reached).
    """
    names, log_values = _starts(start)
    optimizer = check_choice("optimizer", optimizer, OPTIMIZERS)
    iterations = check_int("iterations", iterations, low=1)
    rate = check_number("learning_rate", learning_rate, low=0.0, low_open=True)
    steps = _steps(duration, dt)
    count = len(log_values)
    velocities = None if initial_velocities is None else np.tile(np.reshape(initial_velocities, (-1, 3)), (count, 1))
    _, problem = _setup([scene] * count, dt, "symplectic_euler", strain_limit, strain_limit_iterations, device,
                        velocities, duration=duration)
    if initial_positions is not None:
        positions = np.asarray(initial_positions, dtype=np.float32).reshape(-1, 3)
        problem.parameters["initial_positions"].assign(np.tile(positions, (count, 1)))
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
                         loss=float(best_losses[best]), start=best, iterations=iterations, history=history)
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
                     start=best, iterations=iterations, history=history)
