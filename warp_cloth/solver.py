"""The Euler-family solver: ``step(state_in, state_out, control, dt)`` schedules the kernels.

``step`` allocates nothing and never synchronises, so a frame of substeps can be captured as a
CUDA graph. Scratch memory is allocated once, at construction, and only for passes that are on.
"""

from __future__ import annotations

import itertools

import warp as wp

from .errors import ConfigurationError
from .kernels import integrate, strain_limit
from .model import Control, Model, State

# Name -> use_old_velocity flag of the integrate kernels ("forward_euler" names explicit Euler too).
INTEGRATORS = {"symplectic_euler": 0, "explicit_euler": 1, "forward_euler": 1}
SPRING_KERNELS = ("auto", "lattice", "csr")


class EulerSolver:
    """Symplectic (the seed paper's equation 3) or forward Euler with Provot strain limiting.

    Args:
        model: the finalized Model.
        integrator: "symplectic_euler" or "explicit_euler".
        strain_limit: Provot's tau: springs longer than (1 + tau) rest length are shortened after
            each position update; None turns strain limiting off.
        strain_limit_iterations: Gauss-Seidel sweeps over the coloured springs per step.
        spring_kernel: "lattice" (regular grids: neighbours by index arithmetic), "csr" (any
            topology) or "auto" (lattice when the cloth came from ``Cloth.grid``).
        serial: run the spring pass as one thread visiting particles in order, each spring
            evaluated once (fastest on a CPU), or one thread per particle gathering its springs
            (the GPU's way). None picks serial on the CPU and parallel on CUDA. Both give the
            same physics; the sum order differs, so results agree to float rounding.
    """

    def __init__(
        self,
        model: Model,
        *,
        integrator: str = "symplectic_euler",
        strain_limit: float | None = 0.1,
        strain_limit_iterations: int = 8,
        spring_kernel: str = "auto",
        serial: bool | None = None,
    ):
        if integrator not in INTEGRATORS:
            raise ConfigurationError(f"integrator must be one of {sorted(INTEGRATORS)}, got {integrator!r}")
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
        if spring_kernel == "lattice" and model.lattice is None:
            raise ConfigurationError(
                "spring_kernel='lattice' needs a cloth built by Cloth.grid whose springs were not edited; "
                "use 'csr' (or 'auto') for any other topology"
            )
        self.model = model
        self.integrator = integrator
        self.strain_limit = None if strain_limit is None else float(strain_limit)
        self.strain_limit_iterations = strain_limit_iterations
        self.use_lattice = model.lattice is not None and spring_kernel != "csr"
        self.serial = model.device.is_cpu if serial is None else bool(serial)
        self._force_accumulator = (
            wp.zeros(model.particle_count, dtype=wp.vec3, device=model.device) if self.serial else None
        )
        self._use_old_velocity = INTEGRATORS[integrator]
        self._plans: dict = {}
        self._limiting = self.strain_limit is not None and model.limit_count > 0
        self._x_predicted = (
            wp.empty(model.particle_count, dtype=wp.vec3, device=model.device) if self._limiting else None
        )

    def step(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """Advance one step of ``dt`` seconds from ``state_in`` into ``state_out``.

        The launches for a given (states, control, dt) are recorded the first time and replayed
        after, which keeps Python's per-launch cost out of small scenes.
        """
        key = (id(state_in), id(state_out), id(control), float(dt))
        plan = self._plans.get(key)
        if plan is None:
            if len(self._plans) >= 8:
                self._plans.clear()
            plan = self._plans[key] = self._record(state_in, state_out, control, float(dt))
        for launch in plan:
            launch()

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        """The step as a list of zero-argument callables (recorded Warp launches)."""
        model = self.model
        device = model.device
        springs = model.lattice_springs if self.use_lattice else (model.forward if self.serial else model.adjacency)
        inputs = [springs, model.particles, control.inputs, state_in.x, state_in.v, dt, self._use_old_velocity]
        outputs = [state_out.x, state_out.v]
        if self.serial:
            kernel = (integrate.integrate_springs_lattice_serial if self.use_lattice
                      else integrate.integrate_springs_csr_serial)
            plan = [_record(kernel, 1, [*inputs, self._force_accumulator], outputs, device)]
        else:
            kernel = integrate.integrate_springs_lattice if self.use_lattice else integrate.integrate_springs_csr
            plan = [_record(kernel, model.particle_count, inputs, outputs, device)]
        if self._limiting:
            plan += self._record_strain_limit(state_out, dt)
        return plan

    def _record_strain_limit(self, state: State, dt: float) -> list:
        model = self.model
        device = model.device
        max_stretch = 1.0 + self.strain_limit
        if self.serial:
            return [_record(
                strain_limit.limit_strain_serial, 1,
                [model.limit_indices, model.limit_rest_length, model.inv_mass, max_stretch, model.limit_count,
                 self.strain_limit_iterations, model.particles, 1.0 / dt, self._x_predicted],
                [state.x, state.v], device,
            )]
        plan = [_record(strain_limit.copy_positions, model.particle_count, [state.x], [self._x_predicted], device)]
        starts = model.limit_color_starts
        for _iteration in range(self.strain_limit_iterations):
            for begin, end in itertools.pairwise(starts):
                plan.append(_record(
                    strain_limit.limit_strain, end - begin,
                    [model.limit_indices, model.limit_rest_length, model.inv_mass, max_stretch, begin],
                    [state.x], device,
                ))
        plan.append(_record(
            strain_limit.apply_position_correction, model.particle_count,
            [model.particles, self._x_predicted, 1.0 / dt], [state.x, state.v], device,
        ))
        return plan


def _record(kernel, dim, inputs, outputs, device):
    """A recorded launch: its ``launch`` method replays it with the bound arguments."""
    return wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device, record_cmd=True).launch
