"""The fused CPU step (``kernels/fused_step.py``): where it applies, when "auto" picks it, and the host loop.

On the CPU a small cloth's step is launch-bound (about 5 us a launch on one thread, and a
50-particle step is 2 to 6 launches). ``FusedSteps`` runs an Euler solver's steps through
``fused_euler_steps``: a whole ``Simulator.step(n)`` in one launch, the same passes in the same
order as the recorded plan, so positions and velocities are the plan's to the bit. The launch
stops early only where the self-contact lists must be rebuilt; the host then runs the recorded
rebuild and the next launch resumes that step at its listed contact and goes on with the rest.

It applies to symplectic and explicit Euler with the serial spring pass on the CPU, strain limiting
on or off, self-contact through neighbour lists in one iteration, colliders (still or moving);
anything else runs the recorded plan.
"""

from __future__ import annotations

import ctypes

import warp as wp

from ..errors import ConfigurationError
from ..kernels import fused_step
from ..model import Control, State
from .base import _Identity, _record

__all__ = ["FUSED_MAX_PARTICLES", "FusedSteps", "check_fused", "direct_cpu_call", "unfusable"]

# fused=None ("auto") fuses cloths up to this many particles (all worlds together): where it was measured
# faster. Hung cloths, unfused time / fused time a step, in calls of step(1) and step(33), self-collision
# off / on (benchmarks/peers_profile.py --fused-sweep, 5 paired repeats, thread CPU time, 2-core CPU under
# load 9-11, Warp 1.20.1, 2026-12-17; results/fused_sweep_cpu.json): 50 particles 1.90 / 2.92 and
# 2.45 / 3.70; 400: 1.13 / 1.24, 1.16 / 1.26; 900: 1.04 / 1.07, 1.08 / 1.10; 4096: 1.01 / 1.01, 1.05 / 1.02;
# 16384: 1.02 / 1.00, 1.03 / 1.01 (slowest repeat 1.00: the launches saved are lost in the arithmetic).
# Beyond 4096 the plan, each pass its own launch, runs as fast and can be profiled stage by stage.
FUSED_MAX_PARTICLES = 4096
# Recorded launches kept: one per (state a, state b, control, dt) in use; more are dropped.
MAX_LAUNCHES = 8


def unfusable(solver) -> str | None:
    """Why ``solver`` cannot run fused steps (a phrase), or None where it can."""
    model, contacts = solver.model, solver.contacts
    if not model.device.is_cpu:
        return "runs on the CPU only (CUDA replays each frame as a captured graph)"
    if not getattr(solver, "serial", False) or getattr(solver, "tiles", False):
        return "needs the serial spring pass (serial=None or True, spring_kernel other than 'lattice_tiles')"
    if contacts is not None:
        if contacts.self_collision and contacts.lists is None:
            return "needs self-contact through neighbour lists (not the BVH triangle search)"
        if contacts.self_collision and contacts.iterations != 1:
            return "runs one self-contact iteration a step (self_collision_iterations=1)"
    return None


class FusedSteps:
    """Steps of an EulerSolver in one launch each ``advance`` (see the module docstring).

    Args:
        solver: the EulerSolver whose passes these are (its scratch, springs, strain limit and contacts).
    """

    def __init__(self, solver):
        model = solver.model
        self.solver = solver
        device = model.device
        self._requested = wp.zeros(2, dtype=int, device=device)  # steps; 1 if the first resumes a stopped one
        self._progress = wp.zeros(2, dtype=int, device=device)
        self._requested_host = self._requested.numpy()  # views of CPU memory: no copy per launch
        self._progress_host = self._progress.numpy()
        self._x_predicted = solver._x_predicted if solver._x_predicted is not None else solver._scratch()
        self._contact = fused_step.FusedContact()
        self._contact.enabled = 0
        self._obstacles = fused_step.FusedColliders()
        self._obstacles.enabled = 0
        if model.colliders is not None:
            self._obstacles.enabled = 1
            self._obstacles.moving = int(bool(model.colliders_moving))
            self._obstacles.count = model.collider_count
            self._obstacles.colliders = model.colliders
        contacts = solver.contacts
        if contacts is not None and contacts.self_collision:
            self._contact.enabled = 1
            self._contact.contact = contacts.contact
            self._contact.table = contacts.grid.table
            self._contact.lists = contacts.lists
            self._contact.dx = contacts.dx
            self._contact.dv = contacts.dv
            self._contact.count = contacts.count
        self._launches: dict = {}
        self._rebuild = None
        self.launches = 0
        """How many fused launches have run (a diagnostic: steps per launch is what fusing saves)."""
        self.stops = 0
        """How many of them stopped early for a rebuild of the neighbour lists."""

    def _launch(self, state_a: State, state_b: State, control: Control, dt: float):
        key = (_Identity(state_a), _Identity(state_b), _Identity(control), dt)
        launch = self._launches.get(key)
        if launch is None:
            if len(self._launches) >= MAX_LAUNCHES:
                self._launches.clear()
            solver, model = self.solver, self.solver.model
            springs = solver._forward_rows if solver._forward_rows is not None else solver._springs()
            limiting = solver._limiting
            obstacles = self._obstacles
            if obstacles.enabled:  # a struct per Control: the twists are the Control's arrays
                obstacles = fused_step.FusedColliders()
                for name in ("enabled", "moving", "count", "colliders"):
                    setattr(obstacles, name, getattr(self._obstacles, name))
                obstacles.linear_velocity = control.collider_linear_velocity
                obstacles.angular_velocity = control.collider_angular_velocity
            launch = self._launches[key] = direct_cpu_call(fused_step.launch_fused_steps(
                springs, model.particles, model.limit_indices, model.limit_rest_length, control.inputs, obstacles,
                dt, solver._use_old_velocity, 1.0 + solver.strain_limit if limiting else 1.0,
                model.limit_count if limiting else 0, solver.strain_limit_iterations, self._requested,
                solver._force_accumulator, self._x_predicted, self._contact, state_a, state_b, self._progress,
                record=True))
        return launch

    def _rebuild_stages(self, states: list) -> list:
        """The recorded list rebuild (reach, hash, lists) over either State's positions: {id(x): stages}."""
        if self._rebuild is None or any(id(state.x) not in self._rebuild for state in states):
            # Each launch as a direct call: ~30 us of argument packing saved per rebuild (4 launches at 30 x 30).
            record = self.solver.contacts.record_rebuild
            self._rebuild = {id(state.x): record(state, _direct_record) for state in states}
        return self._rebuild

    def advance(self, states: list, control: Control, dt: float, substeps: int) -> None:
        """``substeps`` steps of ``dt`` [s] from ``states[0]``, swapping ``states`` (a list of two) after each.

        Where a step stops for a list rebuild, the host rebuilds and the next launch resumes that step at
        its listed contact (from the step's input and output States, in that order) and goes on.
        """
        dt = float(dt)
        remaining = int(substeps)
        resume = 0
        # Each launch begins at least one step and a resumed step cannot stop again, so 2 launches a step
        # are the most a run needs; more would mean the launch loop no longer makes progress.
        launches_left = 2 * remaining + 1
        while remaining > 0 or resume:
            if launches_left == 0:
                raise RuntimeError(f"fused CPU steps made no progress: {remaining} of {substeps} steps left after "
                                   f"{2 * int(substeps) + 1} launches (a bug: please report it; fused=False avoids it)")
            launches_left -= 1
            self._requested_host[0] = remaining + resume
            self._requested_host[1] = resume
            pair = [states[1], states[0]] if resume else states
            self._launch(pair[0], pair[1], control, dt)()
            self.launches += 1
            done = int(self._progress_host[0])
            if done % 2:
                pair.reverse()
            states[:] = pair
            remaining -= done - resume
            resume = 0
            if self._progress_host[1]:  # the last step stopped before its contact passes: rebuild, then resume it
                self.stops += 1
                for stage in self._rebuild_stages(states)[id(states[0].x)]:
                    stage()
                resume = 1

    def step(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """One step of ``dt`` [s] from ``state_in`` into ``state_out`` (``advance`` of one step: a stop for a
        list rebuild is resumed the same way)."""
        self.advance([state_in, state_out], control, dt, 1)


def _direct_record(kernel, dim, inputs, outputs, device):
    """``_record`` whose replay is a ``direct_cpu_call`` (the rebuild's launches, run from the host loop)."""
    replay = _record(kernel, dim, inputs, outputs, device)
    return None if replay is None else direct_cpu_call(replay)


def check_fused(solver, fused: bool | None) -> bool:
    """Whether ``solver`` runs fused steps: ``fused`` True (refused where it cannot), False, or None ("auto")."""
    if fused is not None and not isinstance(fused, bool):
        raise ConfigurationError(f"fused_steps must be True, False or None (auto), got {fused!r}")
    reason = unfusable(solver)
    if fused:
        if reason is not None:
            raise ConfigurationError(f"fused_steps=True {reason}; leave fused_steps unset (auto) or False")
        return True
    if fused is None:
        return reason is None and solver.model.particle_count <= FUSED_MAX_PARTICLES
    return False


# Warp versions whose CPU launch layout direct_cpu_call was checked against (struct fields in the kernel's argument
# order, bounds first): another version takes wp.Launch.launch, slower by ~15 us a call, never a wrong layout.
DIRECT_CALL_WARP_VERSIONS = ((1, 20),)


def direct_calls_verified() -> bool:
    """Whether this Warp's version is one direct_cpu_call was checked against."""
    return tuple(int(part) for part in wp.__version__.split(".")[:2]) in DIRECT_CALL_WARP_VERSIONS


def direct_cpu_call(replay):
    """A zero-argument callable that runs a recorded CPU launch (``replay``, a ``wp.Launch``'s bound
    ``launch``) by calling its compiled entry point with an argument block packed once.

    ``wp.Launch.launch`` on the CPU packs its arguments into a fresh ctypes struct every call:
    about 5 us plus ~0.5 us per parameter (15 us for the fused kernel's 20), where the call itself
    is under 1 us. The struct is packed here the way Warp's ``invoke`` packs it, from the same
    recorded values, so the kernel sees the same arguments. Where this Warp lays a launch out
    otherwise (no ``hooks.forward``, tiles, an adjoint), the recorded launch is returned as it is.
    """
    if not direct_calls_verified():
        return replay
    command = getattr(replay, "__self__", None)
    try:
        params = command.params
        forward = command.hooks.forward
        arguments = command.kernel.adj.args
        if command.adjoint or command.block_dim > 1 or not forward or len(params) != len(arguments) + 1:
            return replay
        fields = [(argument.label, type(value)) for argument, value in zip(arguments, params[1:], strict=True)]
        block = type("ArgsStruct", (ctypes.Structure,), {"_fields_": fields})()
        for (name, _kind), value in zip(fields, params[1:], strict=True):
            setattr(block, name, value)
    except (AttributeError, TypeError):
        return replay
    bounds, pointer = ctypes.byref(params[0]), ctypes.byref(block)

    def call():
        forward(bounds, pointer)

    call.keep = (command, block)  # the launch holds the arrays the block points at
    return call
