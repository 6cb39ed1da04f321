"""``value_and_grad``: a loss of a whole run and its gradients by reverse mode (``wp.Tape``), with checkpointing.

On the CPU a run without grippers or contact is one forward launch and one hand-written reverse
launch (``fused_run.py``). Otherwise, without checkpointing one tape records every step; each
step's arrays (``StepArrays``) stay alive for the backward pass. With ``checkpoint_every=k`` a first
run without a tape keeps the State of every k-th step; then segment by segment, from the last, the
k steps are run again on a tape and differentiated, the adjoint of the segment's first State handed
to the segment before. Both add the same adjoints in the same order, so on the CPU they give the
same gradient to the bit.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .._validate import check_bool, check_choice, check_int, check_number, did_you_mean, finite_points
from ..errors import ConfigurationError
from ..options import SimOptions
from ..stability import stable_step
from .contact import SelfCollision
from .fused_run import FusedRun, fuses
from .fused_run import memory as fused_memory
from .loss_plan import LossPlan
from .problem import PARAMETERS, Problem, StepArrays, scenes_of

__all__ = ["DIFFERENTIABLE_INTEGRATORS", "memory_estimate", "value_and_grad"]

DIFFERENTIABLE_INTEGRATORS = ("symplectic_euler",)
_DEFAULT_ITERATIONS = SimOptions().strain_limiting.iterations
# Refuse a dt this many times the stable-step estimate, as the Simulator does.
_STEP_REFUSAL_FACTOR = 2.0


def _check_wrt(wrt) -> list:
    names = [wrt] if isinstance(wrt, str) else list(wrt) if isinstance(wrt, (list, tuple)) else None
    if not names:
        raise ConfigurationError(f"wrt must be a parameter name or a non-empty list of them ({', '.join(PARAMETERS)}), "
                                 f"got {wrt!r}")
    for name in names:
        if not isinstance(name, str) or name not in PARAMETERS:
            hint = did_you_mean(name, PARAMETERS) if isinstance(name, str) else ""
            raise ConfigurationError(f"wrt names {name!r}, which is not differentiable{hint}; choose from "
                                     f"{', '.join(PARAMETERS)}")
    return list(dict.fromkeys(names))


def _check_contact_wrt(names: list, problem: Problem) -> None:
    if "gripper_waypoints" in names and problem.grippers is None:
        raise ConfigurationError("wrt names gripper_waypoints but the scene has no gripper (scene.add_gripper)")
    if "collider_friction" in names and not problem.colliding:
        raise ConfigurationError("wrt names collider_friction but the scene has no collider (scene.add_collider)")
    if "collider_friction" in names and problem.world_count > 1:
        counts = np.diff(problem.model.colliders.world_start.numpy())
        if len(set(counts.tolist())) > 1:
            raise ConfigurationError("wrt names collider_friction but the worlds have different numbers of "
                                     f"colliders ({counts.tolist()}); give each world the same colliders")


def _steps(duration, dt) -> int:
    duration = check_number("duration", duration, low=0.0, low_open=True, unit="s")
    dt = check_number("dt", dt, low=0.0, low_open=True, unit="s")
    if dt > duration:
        raise ConfigurationError(f"dt = {dt:g} s is longer than duration = {duration:g} s; take dt <= duration")
    return max(1, round(duration / dt))


def _compile_notice(device, self_collision: bool) -> None:
    """The Simulator's notice when the tape's kernel modules must compile first (a cold cache: ~12 s here)."""
    from .._output import compile_notice
    from ..kernels import diff_contact, diff_fused, diff_loss, diff_reverse, diff_step, diff_triangles

    modules = (diff_step, diff_loss) + ((diff_fused, diff_reverse) if device.is_cpu else ())
    compile_notice(modules + ((diff_contact, diff_triangles) if self_collision else ()), device)


def _setup(scene, dt, integrator, strain_limit, strain_limit_iterations, device, initial_velocities, *,
           duration=None, fps=30.0, gripper_waypoints=None, self_collision=False, collision_thickness=None,
           self_collision_friction=0.3, self_collision_iterations=1, self_collision_triangles="auto"):
    check_choice("integrator", integrator, DIFFERENTIABLE_INTEGRATORS)
    if strain_limit is not None:
        strain_limit = check_number("strain_limit", strain_limit, low=0.0, low_open=True)
    iterations = check_int("strain_limit_iterations", strain_limit_iterations, low=1)
    scenes = scenes_of(scene)
    try:
        device = wp.get_device(device)
    except Exception as error:  # Warp raises plain RuntimeError/ValueError for unknown devices
        raise ConfigurationError(f"device {device!r} is not available: {error}") from None
    if initial_velocities is not None:
        n = scenes[0].cloth.particle_count
        initial_velocities = finite_points("initial_velocities", np.reshape(initial_velocities, (-1, 3))
                                           if np.size(initial_velocities) == len(scenes) * n * 3
                                           else initial_velocities, len(scenes) * n)
    if any(sc.grippers for sc in scenes):
        fps = check_number("fps", fps, low=0.0, low_open=True, unit="1/s")
        if dt > 1.0 / fps:
            raise ConfigurationError(f"dt = {dt:g} s is longer than a frame (1 / fps = {1.0 / fps:g} s): grippers "
                                     f"move frame by frame; use dt <= {1.0 / fps:g} or a lower fps")
    _compile_notice(device, bool(self_collision))
    contact = None
    if check_bool("self_collision", self_collision):
        contact = SelfCollision(
            None if collision_thickness is None else check_number("collision_thickness", collision_thickness,
                                                                  low=0.0, low_open=True, unit="m"),
            check_number("self_collision_friction", self_collision_friction, low=0.0),
            check_int("self_collision_iterations", self_collision_iterations, low=1), self_collision_triangles)
    problem = Problem(scenes, dt=dt, strain_limit=strain_limit, iterations=iterations, device=device,
                      initial_velocities=initial_velocities, duration=duration, fps=fps,
                      gripper_waypoints=gripper_waypoints, self_collision=contact)
    stability = stable_step(problem.model, integrator)
    if dt > _STEP_REFUSAL_FACTOR * stability.dt:
        raise ConfigurationError(f"dt = {dt:g} s is more than {_STEP_REFUSAL_FACTOR:g}x the stable step of "
                                 f"{integrator} ({stability.dt:.3g} s; {stability.note}); "
                                 f"take dt <= {stability.dt:.3g}")
    return scenes, problem


def value_and_grad(scene, loss, wrt, *, duration: float, dt: float, integrator: str = "symplectic_euler",
                   strain_limit: float | None = 0.1, device=None, checkpoint_every: int | None = None,
                   strain_limit_iterations: int = _DEFAULT_ITERATIONS, initial_velocities=None, fps: float = 30.0,
                   gripper_waypoints=None, self_collision: bool = False, collision_thickness: float | None = None,
                   self_collision_friction: float = 0.3, self_collision_iterations: int = 1,
                   self_collision_triangles: bool | str = "auto"):
    """A loss of a run of ``round(duration / dt)`` steps and its gradient with respect to ``wrt``.

    Args:
        scene: a Scene, or a list of W scenes of one topology (worlds; one backward pass for all).
        loss: a ``wc.diff`` loss (PositionLoss, KeypointLoss, ChamferLoss, or sums of them), or one per world.
        wrt: a name or names of ``wc.diff.PARAMETERS``: a Material field (``k_structural`` ...
            ``d_bending``, ``density``, ``air_damping``, ``thickness``), ``ground_friction``,
            ``initial_positions``, ``initial_velocities``, ``wind``, ``gripper_waypoints`` (the tip's
            path: its positions at each gripper trajectory's knots), ``collider_friction`` (each
            collider's Coulomb coefficient).
        duration, dt: the run's length and step [s]. integrator: "symplectic_euler".
        strain_limit: Provot's tau (None: off); strain_limit_iterations: sweeps per step (as the Simulator's).
        device: Warp device (default Warp's). checkpoint_every: keep every k-th State and recompute
            in between (memory ~ steps / k States plus k steps' arrays); None keeps every step.
        initial_velocities: (n, 3) [m s^-1] (or (W, n, 3)) at the start; default at rest. Pinned
            particles start at rest whatever is given.
        fps: frames per second [1/s]: grippers and moving colliders move frame by frame as in
            ``Simulator.run(duration, fps)`` (each held particle reaches its place in the tool frame at
            every frame's end). gripper_waypoints: the tip's path to run, one (K, 3) array [m] per
            gripper of the scene (of every world, in order), K its trajectory's knots; default the
            joint path's own (``wc.diff.gripper_waypoints(scene)``). Between knots the joint path's
            tip is displaced by the waypoints' displacement, interpolated in time.
        self_collision, collision_thickness, self_collision_friction, self_collision_iterations,
            self_collision_triangles: the Simulator's self-contact (its options of these names: particle
            pairs, and particle-triangle contact when ``self_collision_triangles`` is True, or "auto" and
            some face edge is longer than the thickness), tested on every candidate of a world each pass.

    Returns:
        ``(loss_value, gradients)``: the loss (a float; for a list of scenes an array (W,)) and
        ``{name: gradient}`` shaped as the field (a float, (n, 3) for positions and velocities, (3,)
        for wind; for a list of scenes each with a leading world axis W); ``gripper_waypoints``: a
        list of (K, 3) arrays, one per gripper (a list per world); ``collider_friction``: (C,), one
        per collider of the scene ((W, C) for a list of scenes).

    Grippers (closing at t = 0 or naming their particles) and sphere, box, capsule and mesh
    colliders, static or moving along their paths, are differentiated (see kernels/diff_contact.py
    for the derivative at the contact projection and friction's stick/slip switch), and
    self-collision, particle-triangle contact included (kernels/diff_triangles.py: the
    closest-point regions and the contact switch). Each world feels its own scene's wind. Over
    long runs in which the strain limiter holds many springs at their limit the loss itself turns
    rough (which springs a sweep shortens changes with the parameter): the gradient is the exact
    slope of the piece the run is on, which after several hundred steps can differ from the slope
    over a few percent (see the README); compare it with a central difference over the step size
    an optimiser takes before trusting a long horizon.
    """
    names = _check_wrt(wrt)
    steps = _steps(duration, dt)
    if checkpoint_every is not None:
        checkpoint_every = check_int("checkpoint_every", checkpoint_every, low=1)
    _, problem = _setup(scene, dt, integrator, strain_limit, strain_limit_iterations, device, initial_velocities,
                        duration=duration, fps=fps, gripper_waypoints=gripper_waypoints,
                        self_collision=self_collision, collision_thickness=collision_thickness,
                        self_collision_friction=self_collision_friction,
                        self_collision_iterations=self_collision_iterations,
                        self_collision_triangles=self_collision_triangles)
    _check_contact_wrt(names, problem)
    plan = LossPlan(loss, problem, steps)
    value = _run_and_differentiate(problem, plan, steps, checkpoint_every)
    batched = not hasattr(scene, "cloth")
    gradients = problem.gradients(names, world_axis=batched)
    return (value if batched else float(value[0])), gradients


def _run_and_differentiate(problem: Problem, plan: LossPlan, steps: int, every: int | None) -> np.ndarray:
    """Run, fill every parameter's ``.grad``; returns each world's loss (W,) float64."""
    device, count, W = problem.device, problem.count, problem.world_count
    x0 = wp.zeros(count, dtype=wp.vec3, device=device, requires_grad=True)
    v0 = wp.zeros(count, dtype=wp.vec3, device=device, requires_grad=True)
    start = wp.Tape()
    with start:
        problem.derive(x0, v0)
    if fuses(problem):  # the CPU without grippers or contact: one forward and one reverse launch (fused_run.py)
        fused = problem.fused_run
        if fused is None or fused.plan is not plan or fused.steps != steps:  # a fit's next run reuses it
            fused = problem.fused_run = FusedRun(problem, plan, steps)
        value = fused(x0, v0, every)
        start.backward()
        return value
    segment = steps if every is None else every
    bounds = [(a, min(a + segment, steps)) for a in range(0, steps, segment)]
    value = None
    if len(bounds) > 1:
        value, checkpoints = _forward_keeping(problem, plan, steps, segment, x0, v0)
    adjoint = None
    for a, b in reversed(bounds):
        x, v = (x0, v0) if a == 0 else _restored(problem, *checkpoints[a])
        loss = wp.zeros(W, dtype=float, device=device, requires_grad=True)
        tape = wp.Tape()
        with tape:
            if a == 0 and 0 in plan.steps:
                plan.apply(0, x, loss)
            end_x, end_v = x, v
            for t in range(a + 1, b + 1):
                control = problem.before_step(t - 1, end_x)
                out = problem.step(end_x, end_v, problem.step_arrays(requires_grad=True), tape, control)
                end_x, end_v = out.x, out.v
                if t in plan.steps:
                    plan.apply(t, end_x, loss)
        if value is None:
            value = loss.numpy().astype(np.float64)
        if adjoint is not None:
            end_x.grad.assign(adjoint[0])
            end_v.grad.assign(adjoint[1])
        loss.grad.fill_(1.0)
        tape.backward()
        adjoint = (x.grad, v.grad)
        del tape  # not reset(): that would zero the gradients gathered so far
    start.backward()
    return value


def forward_steps(problem: Problem, x, v, steps: int):
    """A run without a tape from (x, v): yields (t, x, v) after each step t = 1 .. steps. The yielded arrays
    are one of two buffers the run reuses: read or copy them before the next step."""
    buffers = [problem.step_arrays(requires_grad=False) for _ in range(2)]
    for t in range(1, steps + 1):
        out = buffers[t % 2]
        out.clear()
        problem.step(x, v, out, control=problem.before_step(t - 1, x))
        x, v = out.x, out.v
        yield t, x, v


def _forward_keeping(problem: Problem, plan: LossPlan, steps: int, every: int, x0, v0):
    """A run without a tape keeping the State at steps 0, k, 2k ...; returns (loss per world, {step: (x, v)})."""
    device, count = problem.device, problem.count
    loss = wp.zeros(problem.world_count, dtype=float, device=device)
    checkpoints = {}
    if 0 in plan.steps:
        plan.apply(0, x0, loss)
    for t, x, v in forward_steps(problem, x0, v0, steps):
        if t in plan.steps:
            plan.apply(t, x, loss)
        if t % every == 0 and t < steps:
            saved = (wp.empty(count, dtype=wp.vec3, device=device), wp.empty(count, dtype=wp.vec3, device=device))
            problem.copy_state(x, v, *saved)
            checkpoints[t] = saved
    return loss.numpy().astype(np.float64), checkpoints


def _restored(problem: Problem, x_saved, v_saved):
    """A checkpoint's State as fresh arrays with gradients (the segment's start)."""
    x = wp.empty_like(x_saved, requires_grad=True)
    v = wp.empty_like(v_saved, requires_grad=True)
    problem.copy_state(x_saved, v_saved, x, v)
    return x, v


def memory_estimate(scene, *, duration: float, dt: float, strain_limit: float | None = 0.1,
                    strain_limit_iterations: int = _DEFAULT_ITERATIONS, checkpoint_every: int | None = None,
                    self_collision: bool = False, self_collision_iterations: int = 1,
                    self_collision_triangles: bool | str = "auto") -> dict:
    """Device bytes a ``value_and_grad`` run holds for its tape, from the arrays it allocates per step.

    Returns ``bytes_per_step`` (one taped step: forces, the Euler update and the end State, each
    with its gradient), ``steps``, ``taped_steps`` (steps alive at once: all, or
    ``checkpoint_every``), ``checkpoint_bytes`` (saved States), ``scratch_bytes`` (the strain
    limiter's rows, one per sweep and colour, shared by all steps) and ``peak_bytes`` (all of
    these; the Model and loss arrays, a few arrays of the cloth's size, come on top): the taped
    path, the GPU's (and the CPU's with grippers or contact). ``cpu_fused``: the CPU's path without
    grippers or contact (``fused_run.py``; None where it does not apply): ``bytes_per_step`` (kept
    rows, each spring's inverse length and extension, and sweep log, or with ``keeps_rows`` False the
    end State alone), ``peak_bytes`` (with one loss step; each further one holds 24 B per particle).
    """
    steps = _steps(duration, dt)
    if checkpoint_every is not None:
        checkpoint_every = check_int("checkpoint_every", checkpoint_every, low=1)
    _, problem = _setup(scene, dt, "symplectic_euler", strain_limit, strain_limit_iterations, "cpu", None,
                        duration=duration, self_collision=self_collision,
                        self_collision_iterations=self_collision_iterations,
                        self_collision_triangles=self_collision_triangles)
    limiting = bool(problem.sweeps)
    passes = (problem.contact.collider_passes, problem.contact.pair_passes)
    per_step = StepArrays.nbytes(problem.count, limiting, True, *passes)
    taped = steps if checkpoint_every is None else min(checkpoint_every, steps)
    saved = 0 if checkpoint_every is None else ((steps - 1) // checkpoint_every) * problem.count * 24
    # The strain limiter's sweep rows (one scratch for all steps) and, with checkpointing, the
    # two untaped step buffers of its first run.
    scratch = (problem.sweeps + 1) * problem.count * 24 if limiting else 0
    buffers = 0 if checkpoint_every is None else 2 * StepArrays.nbytes(problem.count, limiting, False, *passes)
    return {"bytes_per_step": per_step, "steps": steps, "taped_steps": taped, "checkpoint_bytes": saved,
            "scratch_bytes": scratch, "peak_bytes": taped * per_step + saved + scratch + buffers,
            "cpu_fused": fused_memory(problem, steps, checkpoint_every, 1) if fuses(problem) else None}
