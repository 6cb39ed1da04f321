"""``wc.search(..., method="gradient")``: refine the best batched candidate's gripper paths by gradient.

After the batched search, the best candidate's task is rebuilt and its grippers' path waypoints
(the tool tip's positions at each trajectory knot, ``wc.diff.gripper_waypoints``) are moved down
the gradient of a smooth surrogate of the task metric, ``wc.diff.value_and_grad(...,
"gripper_waypoints")``:

- ``coverage`` (Spread; larger is better): the mean squared distance of the particles at the end
  to the cloth laid flat (its rest shape on the table) around their final centroid. A flat,
  spread cloth covers the most.
- ``fold_error`` (Fold; smaller is better): the mean squared distance between each particle of
  the folded half and its mirror particle at the end (SoftGym's ClothFold measure, squared), as
  two position losses, each half's target the other's latest final positions: at the current
  paths the gradient is the pair distance's, through both particles of each pair.

Each step moves the waypoints (all but the first, where the gripper closes) against the gradient,
scaled so that the waypoint moving most moves ``step_size`` [m], solves the arm's IK along the new
waypoints (same knot times, the tool's orientation held), and simulates the new task with the
Simulator: the step is kept if the true metric improves, else the step size is halved. The
result (``SearchResult.refinement``) reports the batched best and the refined score, the gain,
each step's surrogate loss and score, and the refined task.
"""

from __future__ import annotations

import time

import numpy as np

from ._validate import check_int, check_number
from .errors import ConfigurationError
from .robots import JointTrajectory, UnreachableTarget

__all__ = ["GRADIENT_METRICS", "check_refinement", "refine_best"]

GRADIENT_METRICS = ("coverage", "fold_error")
"""The metrics ``method="gradient"`` has a smooth surrogate for."""


def _surrogate(metric: str, task, positions: np.ndarray):
    """The smooth loss of ``metric`` given the latest run's final positions (n, 3) [m]."""
    from . import diff

    if metric == "coverage":
        flat = task.cloth.positions.astype(np.float64)
        target = flat + np.r_[positions[:, :2].mean(axis=0) - flat[:, :2].mean(axis=0), 0.0]
        return diff.PositionLoss(target)
    nx, ny = task.cloth.lattice.nx, task.cloth.lattice.ny
    index = np.arange(nx * ny).reshape(ny, nx)
    half = ny // 2
    moved, stayed = index[:half].reshape(-1), index[::-1][:half].reshape(-1)
    # Each side's target is the other side's current place: at the current paths this sum's gradient
    # is that of the mean squared distance between mirror particles (both ends move).
    return diff.PositionLoss(positions[stayed], particles=moved) + diff.PositionLoss(positions[moved], particles=stayed)


def _with_waypoints(build, waypoints: list):
    """A new task from ``build()`` whose grippers follow ``waypoints`` (one (K, 3) per gripper), by IK along them."""
    refined = build()
    for gripper, points in zip(refined.scene.grippers, waypoints, strict=True):
        trajectory = gripper.trajectory
        q0 = trajectory.joint_values[0]
        rotation = gripper.tool_pose(trajectory.times[0])[:3, :3] if gripper.arm.dof >= 6 else None
        solved = gripper.arm.follow(np.asarray(points[1:], dtype=np.float64), rotation, q0=q0)
        gripper.trajectory = JointTrajectory(trajectory.times, np.concatenate([q0[None], solved]), gripper.arm)
    return refined


def _simulate(task, metric: str, dt: float, duration: float, fps: float, options: dict) -> tuple:
    """(score, final positions) of the Simulator's run of ``task``."""
    from .simulator import Simulator
    from .tasks import _with_step

    sim = Simulator(task.scene, **_with_step(dt, options))
    sim.set_positions(task.start_positions)
    sim.run(duration=duration, fps=fps)
    return float(task.metrics(sim)[metric]), sim.positions().astype(np.float64)


def check_refinement(metric, steps, step_size) -> tuple:
    """``(steps, step_size)`` checked, and ``metric`` one with a smooth surrogate; search() asks before any run."""
    steps = check_int("gradient_steps", steps, low=1)
    step_size = check_number("gradient_step_size", step_size, low=0.0, low_open=True, unit="m")
    if metric not in GRADIENT_METRICS:
        raise ConfigurationError(f'method="gradient" refines metric {" or ".join(GRADIENT_METRICS)}, got '
                                 f'{metric!r} (it needs a smooth surrogate of the metric): rank by coverage (a '
                                 f'spread task) or fold_error (a fold task), or leave method="batched"')
    return steps, step_size


def refine_best(result, *, steps: int = 5, step_size: float = 0.01, fps: float = 30.0) -> dict:
    """Refine ``result``'s best row's gripper waypoints (see the module docstring); returns the report.

    Report keys: ``batched_score`` (the best candidate as the batch ran it), ``score`` (refined),
    ``gain`` (improvement in the metric's better direction: > 0 is better), ``steps`` (per step:
    surrogate ``loss``, ``score``, ``accepted``, ``step_size`` [m]), ``waypoints`` (the refined
    ones, one (K, 3) per gripper), ``task`` (the refined task), ``wall_time_s``.
    """
    from . import diff

    steps, step_size = check_refinement(result.metric, steps, step_size)
    start = time.perf_counter()
    row = result.best
    options = dict(result.options)
    device = options.pop("device", None)
    task = result.task(**row["candidate"])
    if not task.scene.grippers:
        raise ConfigurationError("the best candidate's task has no gripper: nothing to refine")
    dt, duration = row["dt"], row["duration"]
    simulator_options = {**options, "device": device}
    score, positions = _simulate(task, result.metric, dt, duration, fps, simulator_options)
    batched = score
    better = (lambda a, b: a > b) if result.maximize else (lambda a, b: a < b)
    waypoints = diff.gripper_waypoints(task.scene)
    current = task
    history = []
    strain_limit = options.get("strain_limit", 0.1)
    for _ in range(steps):
        loss = _surrogate(result.metric, current, positions)
        value, grads = diff.value_and_grad(current.scene, loss, "gripper_waypoints", duration=duration, dt=dt,
                                           fps=fps, device=device, strain_limit=strain_limit,
                                           gripper_waypoints=waypoints)
        gradient = [g.astype(np.float64) for g in grads["gripper_waypoints"]]
        for g in gradient:
            g[0] = 0.0  # the grasp stays where the gripper closes
        largest = max(float(np.linalg.norm(g, axis=1).max()) for g in gradient)
        entry = {"loss": float(value), "step_size": step_size, "accepted": False, "score": None}
        history.append(entry)
        if largest == 0.0:
            break
        trial = [w - (step_size / largest) * g for w, g in zip(waypoints, gradient, strict=True)]
        try:
            candidate = _with_waypoints(lambda: result.task(**row["candidate"]), trial)
            trial_score, trial_positions = _simulate(candidate, result.metric, dt, duration, fps, simulator_options)
        except UnreachableTarget:
            trial_score = None
        entry["score"] = trial_score
        if trial_score is not None and better(trial_score, score):
            entry["accepted"] = True
            score, positions, waypoints, current = trial_score, trial_positions, trial, candidate
        else:
            step_size *= 0.5
    gain = (score - batched) if result.maximize else (batched - score)
    return {"batched_score": batched, "score": score, "gain": gain, "steps": history, "waypoints": waypoints,
            "task": current, "wall_time_s": time.perf_counter() - start}
