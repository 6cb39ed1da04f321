"""What every solver shares: option checks, the recorded plan of a step, and Provot strain limiting.

``step`` allocates nothing and never synchronises once a plan is recorded, so a frame of
substeps can be captured as a CUDA graph. Scratch memory is allocated at construction, and
only for passes that are on. A plan is the list of a step's stages (zero-argument callables
replaying recorded launches), recorded once per (state_in, state_out, control, dt) and bound
to those objects and that dt: replaying it reads nothing a later call can change.
"""

from __future__ import annotations

import itertools

import warp as wp

from ..errors import ConfigurationError
from ..kernels import strain_limit
from ..kernels.launch import launch
from ..model import Control, Model, State
from .lattice_tiles import TiledStrainLimit

__all__ = ["EULER_INTEGRATORS", "INTEGRATORS", "MAX_PLANS", "SPRING_KERNELS", "Solver"]

# Euler name -> use_old_velocity flag of the integrate kernels ("forward_euler" names explicit Euler too).
EULER_INTEGRATORS = {"symplectic_euler": 0, "explicit_euler": 1, "forward_euler": 1}
INTEGRATORS = (*EULER_INTEGRATORS, "rk4", "implicit_euler", "xpbd")
SPRING_KERNELS = ("auto", "lattice", "csr", "lattice_tiles")
# Plans kept per solver: one per (state_in, state_out, control, dt) in use; more are dropped.
MAX_PLANS = 8


class Solver:
    """What every integrator shares: option checks, strain limiting, recorded launches.

    Args:
        model: the finalized Model.
        strain_limit: Provot's tau: springs longer than (1 + tau) rest length are shortened after
            each position update; None turns strain limiting off.
        strain_limit_iterations: Gauss-Seidel sweeps over the coloured springs per step.
        spring_kernel: "lattice" (regular grids: neighbours by index arithmetic), "csr" (any
            topology), "auto" (lattice when the cloth came from ``Cloth.grid``) or "lattice_tiles"
            (the lattice, Euler's spring pass from shared-memory tiles: ``kernels.tile_springs``).
        contacts: a ``collision.ContactPasses`` run at the end of each step (self-collision and
            colliders); None runs none.
    """

    integrator = "base"

    def __init__(
        self,
        model: Model,
        *,
        strain_limit: float | None = 0.1,
        strain_limit_iterations: int = 8,
        spring_kernel: str = "auto",
        contacts=None,
    ):
        if strain_limit is not None:
            if isinstance(strain_limit, bool) or not isinstance(strain_limit, (int, float)):
                raise ConfigurationError(f"strain_limit must be a number > 0 or None, got {strain_limit!r}")
            if not (strain_limit > 0.0 and strain_limit < float("inf")):
                raise ConfigurationError(f"strain_limit must be > 0 (or None to turn it off), got {strain_limit}")
        if isinstance(strain_limit_iterations, bool) or not isinstance(strain_limit_iterations, int) \
                or strain_limit_iterations < 1:
            raise ConfigurationError(
                f"strain_limit_iterations must be an integer >= 1, got {strain_limit_iterations!r}"
            )
        if spring_kernel not in SPRING_KERNELS:
            raise ConfigurationError(f"spring_kernel must be one of {SPRING_KERNELS}, got {spring_kernel!r}")
        if spring_kernel in ("lattice", "lattice_tiles") and model.lattice is None:
            raise ConfigurationError(
                f"spring_kernel={spring_kernel!r} needs a cloth built by Cloth.grid whose springs were not edited; "
                "use 'csr' (or 'auto') for any other topology"
            )
        self.model = model
        self.strain_limit = None if strain_limit is None else float(strain_limit)
        self.strain_limit_iterations = strain_limit_iterations
        self.use_lattice = model.lattice is not None and spring_kernel != "csr"
        # (state_in, state_out, control, dt) -> plan. The key holds the objects themselves, so no
        # other object can take their place while the plan lives (an id() could be reused).
        self._plans: dict = {}
        self.contacts = contacts if contacts is not None and contacts.active else None
        self._limiting = self.strain_limit is not None and model.limit_count > 0
        self._x_predicted = self._scratch() if self._limiting else None
        # lattice_tiles: one launch per sweep (solvers/lattice_tiles.py), None where the springs do not fit it.
        self._tiled_limit = TiledStrainLimit.from_model(model) if self._limiting and spring_kernel == "lattice_tiles" \
            else None

    def _scratch(self) -> wp.array:
        return wp.zeros(self.model.particle_count, dtype=wp.vec3, device=self.model.device)

    def step(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """Advance one step of ``dt`` seconds from ``state_in`` into ``state_out``.

        The launches for a given (states, control, dt) are recorded the first time and replayed
        after, which keeps Python's per-launch cost out of small scenes.
        """
        for stage in self.step_plan(state_in, state_out, control, dt):
            stage()

    def advance(self, states: list, control: Control, dt: float, substeps: int) -> None:
        """``substeps`` steps of ``dt`` [s] from ``states[0]`` into ``states[1]``, the list swapped after each
        (``states[0]`` ends as the current State). Nothing on the host runs between the steps."""
        for _ in range(substeps):
            self.step(states[0], states[1], control, dt)
            states.reverse()

    def step_plan(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        """The recorded stages of one step (recorded on first use for these states, control and dt).

        This is the plan of separate launches. An EulerSolver whose ``fused`` is set (small cloths on the CPU)
        runs the same passes in one ``kernels.fused_step`` launch instead, to the bit the same."""
        dt = float(dt)
        key = (_Identity(state_in), _Identity(state_out), _Identity(control), dt)
        plan = self._plans.get(key)
        if plan is None:
            if len(self._plans) >= MAX_PLANS:
                self._plans.clear()
            plan = self._record(state_in, state_out, control, dt)
            if self._limiting:
                plan += self._record_strain_limit(state_out, control, dt)
            if self.contacts is not None:
                plan += self.contacts.record(state_in, state_out, control, dt, _record)
            plan = [stage for stage in plan if stage is not None]  # zero-count passes launch nothing
            self._plans[key] = plan
        return plan

    def launch_names(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        """The names of the kernels and host calls of ``step_plan``, in order (for checking a schedule; a fused
        solver runs them as one launch)."""
        names = []
        for launch_ in self.step_plan(state_in, state_out, control, dt):
            owner = getattr(launch_, "__self__", None)
            names.append(owner.kernel.key if owner is not None and hasattr(owner, "kernel")
                         else getattr(launch_, "launch_name", getattr(launch_, "__name__", "host call")))
        return names

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        """The integrator's part of a step as a list of stages (zero-argument callables)."""
        raise NotImplementedError

    def _record_strain_limit(self, state: State, control: Control, dt: float) -> list:
        """Provot strain limiting of ``state`` in place: one serial launch on the CPU, a launch per colour on CUDA."""
        model = self.model
        springs = [model.limit_indices, model.limit_rest_length]
        max_stretch = 1.0 + self.strain_limit
        if self._tiled_limit is not None:
            return self._tiled_limit.record(model, state, control, dt, max_stretch, self.strain_limit_iterations,
                                            self._x_predicted)
        if model.device.is_cpu:
            return [strain_limit.limit_strain_in_order(
                *springs, model.particles, control.inv_mass, max_stretch, model.limit_count,
                self.strain_limit_iterations, dt, self._x_predicted, state.x, state.v, record=True)]
        plan = [strain_limit.save_positions(state.x, self._x_predicted, record=True)]
        for _iteration in range(self.strain_limit_iterations):
            for begin, end in itertools.pairwise(model.limit_color_starts):
                plan.append(strain_limit.limit_strain(*springs, control.inv_mass, max_stretch, begin, end, state.x,
                                                      record=True))
        plan.append(strain_limit.correct_velocities(model.particles, control.inv_mass, self._x_predicted, dt,
                                                    state.x, state.v, record=True))
        return plan

    def _springs(self):
        """The gather topology for parallel passes: the lattice struct or the CSR adjacency."""
        return self.model.lattice_springs if self.use_lattice else self.model.adjacency


class _Identity:
    """A dictionary key that is one object itself (compared by identity), holding it alive."""

    __slots__ = ("obj",)

    def __init__(self, obj):
        self.obj = obj

    def __hash__(self) -> int:
        return id(self.obj)

    def __eq__(self, other) -> bool:
        return isinstance(other, _Identity) and other.obj is self.obj


def _record(kernel, dim, inputs, outputs, device):
    """A recorded launch (``ContactPasses.record`` takes this): a callable replaying it, None for dim 0."""
    return launch(kernel, dim, inputs, outputs, device, record=True)
