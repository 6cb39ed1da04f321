"""Solvers: ``step(state_in, state_out, control, dt)`` schedules the kernels of one step.

``step`` allocates nothing and never synchronises, so a frame of substeps can be captured as a
CUDA graph. Scratch memory is allocated once, at construction, and only for passes that are on.
Every solver ends a step with the same Provot strain limiting and ground contact.
"""

from __future__ import annotations

import itertools

import numpy as np
import warp as wp

from ._coloring import color_springs, interleave_by_colour
from .errors import ConfigurationError
from .kernels import implicit, integrate, rk4, strain_limit, xpbd
from .model import Control, Model, State

__all__ = [
    "EULER_INTEGRATORS", "INTEGRATORS", "LATTICE_ROWS_PER_THREAD", "SPRING_KERNELS", "EulerSolver",
    "ImplicitEulerSolver", "RK4Solver", "Solver", "XPBDSolver", "make_solver",
]

# Euler name -> use_old_velocity flag of the integrate kernels ("forward_euler" names explicit Euler too).
EULER_INTEGRATORS = {"symplectic_euler": 0, "explicit_euler": 1, "forward_euler": 1}
INTEGRATORS = (*EULER_INTEGRATORS, "rk4", "implicit_euler", "xpbd")
SPRING_KERNELS = ("auto", "lattice", "csr")
# Rows of one lattice column a parallel Euler thread advances by default (EulerSolver).
LATTICE_ROWS_PER_THREAD = 1


class Solver:
    """What every integrator shares: option checks, strain limiting, recorded launches.

    Args:
        model: the finalized Model.
        strain_limit: Provot's tau: springs longer than (1 + tau) rest length are shortened after
            each position update; None turns strain limiting off.
        strain_limit_iterations: Gauss-Seidel sweeps over the coloured springs per step.
        spring_kernel: "lattice" (regular grids: neighbours by index arithmetic), "csr" (any
            topology) or "auto" (lattice when the cloth came from ``Cloth.grid``).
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
        if spring_kernel == "lattice" and model.lattice is None:
            raise ConfigurationError(
                "spring_kernel='lattice' needs a cloth built by Cloth.grid whose springs were not edited; "
                "use 'csr' (or 'auto') for any other topology"
            )
        self.model = model
        self.strain_limit = None if strain_limit is None else float(strain_limit)
        self.strain_limit_iterations = strain_limit_iterations
        self.use_lattice = model.lattice is not None and spring_kernel != "csr"
        self._plans: dict = {}
        self.contacts = contacts if contacts is not None and contacts.active else None
        self._limiting = self.strain_limit is not None and model.limit_count > 0
        self._x_predicted = self._scratch() if self._limiting else None
        self._particle_views: dict = {}  # Control -> its ParticleModel view (the Control itself is the key)

    def _particles(self, control: Control):
        """The Model's particle struct with the run's inverse masses (``control.inv_mass``) in place of its own."""
        view = self._particle_views.get(control)
        if view is None:
            base = self.model.particles
            view = type(base)()
            for name in ("drag", "drag_enabled", "gravity", "ground_enabled", "ground_height", "contact_radius",
                         "ground_friction"):
                setattr(view, name, getattr(base, name))
            view.inv_mass = control.inv_mass
            self._particle_views[control] = view
        return view

    def _scratch(self) -> wp.array:
        return wp.zeros(self.model.particle_count, dtype=wp.vec3, device=self.model.device)

    def step(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """Advance one step of ``dt`` seconds from ``state_in`` into ``state_out``.

        The launches for a given (states, control, dt) are recorded the first time and replayed
        after, which keeps Python's per-launch cost out of small scenes.
        """
        for launch in self.step_plan(state_in, state_out, control, dt):
            launch()

    def step_plan(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        """The recorded launches of one step (recorded on first use for these states and dt)."""
        key = (id(state_in), id(state_out), id(control), float(dt))
        plan = self._plans.get(key)
        if plan is None:
            if len(self._plans) >= 8:
                self._plans.clear()
            plan = self._record(state_in, state_out, control, float(dt))
            if self._limiting:
                plan += self._record_strain_limit(state_out, control, float(dt))
            if self.contacts is not None:
                plan += self.contacts.record(state_in, state_out, control, float(dt), _record)
            self._plans[key] = plan
        return plan

    def launch_names(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        """The names of the kernels and host calls one step runs, in order (for checking a schedule)."""
        names = []
        for launch in self.step_plan(state_in, state_out, control, dt):
            owner = getattr(launch, "__self__", None)
            names.append(owner.kernel.key if owner is not None and hasattr(owner, "kernel")
                         else getattr(launch, "launch_name", getattr(launch, "__name__", "host call")))
        return names

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        """The integrator's part of a step as a list of zero-argument callables."""
        raise NotImplementedError

    def _record_strain_limit(self, state: State, control: Control, dt: float) -> list:
        model = self.model
        particles = self._particles(control)
        device = model.device
        max_stretch = 1.0 + self.strain_limit
        if device.is_cpu:
            return [_record(
                strain_limit.limit_strain_serial, 1,
                [model.limit_indices, model.limit_rest_length, control.inv_mass, max_stretch, model.limit_count,
                 self.strain_limit_iterations, particles, 1.0 / dt, self._x_predicted],
                [state.x, state.v], device,
            )]
        plan = [_record(strain_limit.copy_positions, model.particle_count, [state.x], [self._x_predicted], device)]
        starts = model.limit_color_starts
        for _iteration in range(self.strain_limit_iterations):
            for begin, end in itertools.pairwise(starts):
                plan.append(_record(
                    strain_limit.limit_strain, end - begin,
                    [model.limit_indices, model.limit_rest_length, control.inv_mass, max_stretch, begin],
                    [state.x], device,
                ))
        plan.append(_record(
            strain_limit.apply_position_correction, model.particle_count,
            [particles, self._x_predicted, 1.0 / dt], [state.x, state.v], device,
        ))
        return plan

    def _springs(self):
        """The gather topology for parallel passes: the lattice struct or the CSR adjacency."""
        return self.model.lattice_springs if self.use_lattice else self.model.adjacency


class EulerSolver(Solver):
    """Symplectic (the seed paper's equation 3) or forward Euler, one fused kernel per step.

    Args (beyond Solver's):
        integrator: "symplectic_euler" or "explicit_euler" ("forward_euler").
        serial: run the spring pass as one thread visiting particles in order, each spring
            evaluated once (fastest on a CPU), or one thread per particle gathering its springs
            (the GPU's way). None picks serial on the CPU and parallel on CUDA. Both give the
            same physics; the sum order differs, so results agree to float rounding.
        lattice_rows_per_thread: for the parallel lattice pass, how many rows of one column a
            thread advances (1: one thread per particle). More rows reuse the spring stencil in
            registers (5 loads per particle instead of 13) but give fewer threads; None picks
            LATTICE_ROWS_PER_THREAD (measured in benchmarks/batch_throughput.py).
        fast_math: compile the parallel spring pass with CUDA fast math (approximate square root
            and division, denormals flushed): faster on a GPU, forces differ at float rounding.
            No effect on the CPU.
        grid_stride: launch the parallel spring pass with Warp's grid-stride loop (True) or one
            thread per item (False, less overhead per thread).
    """

    def __init__(self, model: Model, *, integrator: str = "symplectic_euler", serial: bool | None = None,
                 lattice_rows_per_thread: int | None = None, fast_math: bool = False, grid_stride: bool = True,
                 **options):
        if integrator not in EULER_INTEGRATORS:
            raise ConfigurationError(f"integrator must be one of {list(INTEGRATORS)}, got {integrator!r}")
        if lattice_rows_per_thread is not None and (
                isinstance(lattice_rows_per_thread, bool) or not isinstance(lattice_rows_per_thread, int)
                or lattice_rows_per_thread < 1):
            raise ConfigurationError(
                f"lattice_rows_per_thread must be an integer >= 1 or None, got {lattice_rows_per_thread!r}")
        super().__init__(model, **options)
        self.lattice_rows_per_thread = (LATTICE_ROWS_PER_THREAD if lattice_rows_per_thread is None
                                        else lattice_rows_per_thread)
        self.fast_math = bool(fast_math)
        self.grid_stride = bool(grid_stride)
        self.integrator = integrator
        self.serial = model.device.is_cpu if serial is None else bool(serial)
        self._force_accumulator = self._scratch() if self.serial else None
        self._use_old_velocity = EULER_INTEGRATORS[integrator]

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        model = self.model
        springs = model.lattice_springs if self.use_lattice else (model.forward if self.serial else model.adjacency)
        inputs = [springs, self._particles(control), control.inputs, state_in.x, state_in.v, dt, self._use_old_velocity]
        outputs = [state_out.x, state_out.v]
        if self.serial:
            kernel = (integrate.integrate_springs_lattice_serial if self.use_lattice
                      else integrate.integrate_springs_csr_serial)
            return [_record(kernel, 1, [*inputs, self._force_accumulator], outputs, model.device)]
        rows = self.lattice_rows_per_thread
        if self.use_lattice and rows > 1:
            lattice = model.lattice_springs
            threads = lattice.worlds * -(-lattice.ny // rows) * lattice.nx
            kernel = integrate.kernel_variant(integrate.integrate_springs_lattice_strips, self.fast_math,
                                              self.grid_stride)
            return [_record(kernel, threads, [*inputs, rows], outputs, model.device)]
        kernel = integrate.integrate_springs_lattice if self.use_lattice else integrate.integrate_springs_csr
        kernel = integrate.kernel_variant(kernel, self.fast_math, self.grid_stride)
        return [_record(kernel, model.particle_count, inputs, outputs, model.device)]


class RK4Solver(Solver):
    """Classic fourth-order Runge-Kutta on positions and velocities (four force passes per step)."""

    integrator = "rk4"

    def __init__(self, model: Model, **options):
        super().__init__(model, **options)
        self._stage_x = self._scratch()
        self._stage_v = self._scratch()
        self._acceleration = self._scratch()
        self._sum_v = self._scratch()
        self._sum_a = self._scratch()

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        model = self.model
        n = model.particle_count
        device = model.device
        kernel = rk4.eval_acceleration_lattice if self.use_lattice else rk4.eval_acceleration_csr
        particles = self._particles(control)
        head = [self._springs(), particles, control.inputs]
        plan = []
        stage_x, stage_v = state_in.x, state_in.v
        for weight, first, h in ((1.0, 1, 0.5 * dt), (2.0, 0, 0.5 * dt), (2.0, 0, dt)):
            plan.append(_record(kernel, n, [*head, stage_x, stage_v], [self._acceleration], device))
            plan.append(_record(
                rk4.rk4_stage, n,
                [particles, control.inputs, state_in.x, state_in.v, stage_v, self._acceleration, weight,
                 first, h],
                [self._sum_v, self._sum_a, self._stage_x, self._stage_v], device,
            ))
            stage_x, stage_v = self._stage_x, self._stage_v
        plan.append(_record(kernel, n, [*head, stage_x, stage_v], [self._acceleration], device))
        plan.append(_record(
            rk4.rk4_finish, n,
            [particles, control.inputs, state_in.x, state_in.v, self._sum_v, self._sum_a, self._stage_v,
             self._acceleration, dt],
            [state_out.x, state_out.v], device,
        ))
        return plan


class ImplicitEulerSolver(Solver):
    """Backward Euler linearised once per step (Baraff and Witkin 1998), solved by conjugate gradients.

    Args (beyond Solver's):
        cg_tolerance: relative residual at which CG stops.
        cg_max_iterations: the most CG iterations per step.

    ``last_cg_iterations()`` tells how many iterations the last step used. Each solve starts
    from dv = 0. On the CPU the whole CG is one single-thread launch that stops at the
    tolerance; on CUDA it is warp.optim's CG inside the frame's graph, with device-side
    convergence checks where the driver supports conditional graphs (else always
    ``cg_max_iterations``). The system uses the CSR adjacency (any topology).
    """

    integrator = "implicit_euler"

    def __init__(self, model: Model, *, cg_tolerance: float = 1.0e-5, cg_max_iterations: int = 100, **options):
        if not (isinstance(cg_tolerance, (int, float)) and 0.0 < cg_tolerance < 1.0):
            raise ConfigurationError(f"cg_tolerance must be a number in (0, 1), got {cg_tolerance!r}")
        if isinstance(cg_max_iterations, bool) or not isinstance(cg_max_iterations, int) or cg_max_iterations < 1:
            raise ConfigurationError(f"cg_max_iterations must be an integer >= 1, got {cg_max_iterations!r}")
        super().__init__(model, **options)
        self.cg_tolerance = float(cg_tolerance)
        self.cg_max_iterations = cg_max_iterations
        n = model.particle_count
        self._x_linear = self._scratch()  # positions the system is linearised at
        self._rhs = self._scratch()
        self._inv_diagonal = self._scratch()
        self._dv = self._scratch()
        self._dt = 0.0
        self._last = None
        if model.device.is_cpu:
            # One single-thread launch runs the whole CG (Warp's CG launches a dozen kernels per iteration).
            self._cg_scratch = [self._scratch() for _ in range(4)]
            self._iterations = wp.zeros(1, dtype=int, device=model.device)
            self._cg = None
        else:
            from warp.optim import linear  # only implicit users on CUDA need it

            operator = linear.LinearOperator((3 * n, 3 * n), wp.mat33, model.device, matvec=self._matvec)
            preconditioner = linear.aslinearoperator(self._inv_diagonal)
            self._cg = linear.cg(
                operator, self._rhs, self._dv, tol=self.cg_tolerance, maxiter=cg_max_iterations,
                M=preconditioner, check_every=0, use_cuda_graph=False, run=False,
            )

    def _matvec(self, u, y, z, alpha, beta):
        model = self.model
        wp.launch(implicit.implicit_matvec, dim=model.particle_count,
                  inputs=[model.adjacency, self._matvec_particles, self._x_linear, self._dt, u, y, float(alpha),
                          float(beta)],
                  outputs=[z], device=model.device)

    def _solve(self):
        # Start from zero each step: warm-started from the last dv, Warp's CG stopped after 0
        # iterations on a guess that was 5e-5 off (above the 1e-5 tolerance), which made the
        # scheme gain energy like an explicit one.
        self._dv.zero_()
        self._last = self._cg()

    def last_cg_iterations(self) -> int:
        """CG iterations of the last step (synchronises on CUDA)."""
        if self._cg is None:
            return int(self._iterations.numpy()[0])
        if self._last is None:
            return 0
        iterations = self._last[0]
        return int(iterations.numpy()[0]) if isinstance(iterations, wp.array) else int(iterations)

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        model = self.model
        n = model.particle_count
        device = model.device
        particles = self._particles(control)
        self._dt = dt  # one dt per solver: the matvec reads it
        self._matvec_particles = particles

        if self._cg is None:
            solve = _record(
                implicit.implicit_cg_serial, 1,
                [model.adjacency, particles, state_in.x, dt, self._rhs, self._inv_diagonal,
                 self.cg_tolerance, self.cg_max_iterations, *self._cg_scratch],
                [self._dv, self._iterations], device,
            )
        else:
            solve = self._solve
        return [
            _record(strain_limit.copy_positions, n, [state_in.x], [self._x_linear], device),
            _record(implicit.implicit_rhs, n,
                    [model.adjacency, particles, control.inputs, state_in.x, state_in.v, dt],
                    [self._rhs, self._inv_diagonal], device),
            solve,
            _record(implicit.implicit_finish, n,
                    [particles, control.inputs, state_in.x, state_in.v, self._dv, dt],
                    [state_out.x, state_out.v], device),
        ]


class XPBDSolver(Solver):
    """XPBD: each spring a compliant distance constraint (compliance 1/k, XPBD damping), Gauss-Seidel by colour.

    Args (beyond Solver's):
        xpbd_iterations: sweeps over all springs per step. Few sweeps leave the cloth softer than
            its springs say; the step itself never limits stability.
        serial: all sweeps in one single-thread launch (None: on the CPU) or a launch per colour
            and sweep (the GPU's way); the same updates in the same order.

    Every spring type is a constraint (bending too). Colours come from one world and repeat in
    every world, so a batched world is solved in the same order as alone.
    """

    integrator = "xpbd"

    def __init__(self, model: Model, *, xpbd_iterations: int = 8, serial: bool | None = None, **options):
        if isinstance(xpbd_iterations, bool) or not isinstance(xpbd_iterations, int) or xpbd_iterations < 1:
            raise ConfigurationError(f"xpbd_iterations must be an integer >= 1, got {xpbd_iterations!r}")
        super().__init__(model, **options)
        self.iterations = xpbd_iterations
        self.serial = model.device.is_cpu if serial is None else bool(serial)
        n, m = model.world_particles, model.world_springs
        world_pairs = model.spring_pairs_host[:m]
        colours = color_springs(world_pairs, n)
        every = np.arange(m)
        rows, starts = interleave_by_colour([(every + w * m, colours) for w in range(model.world_count)])
        device = model.device
        rest = model.spring_rest_length.numpy()
        self._springs = wp.array(model.spring_pairs_host[rows], dtype=wp.vec2i, device=device)
        self._rest = wp.array(rest[rows], dtype=float, device=device)
        self._stiffness = wp.array(model.spring_stiffness_host[rows], dtype=float, device=device)
        self._damping = wp.array(model.spring_damping_host[rows], dtype=float, device=device)
        self._lambdas = wp.zeros(len(rows), dtype=float, device=device)
        self._color_starts = starts

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        model = self.model
        n = model.particle_count
        device = model.device
        particles = self._particles(control)
        head = [self._springs, self._rest, self._stiffness, self._damping, control.inv_mass, dt]
        plan = [_record(xpbd.xpbd_predict, n, [particles, control.inputs, state_in.x, state_in.v, dt],
                        [state_out.x, state_out.v], device)]
        # The step's start (state_in.x, untouched by the step) is XPBD's previous position.
        if self.serial:
            plan.append(_record(xpbd.xpbd_solve_serial, 1,
                                [*head, len(self._lambdas), self.iterations, state_in.x, self._lambdas],
                                [state_out.x], device))
        else:
            plan.append(self._lambdas.zero_)
            for _iteration in range(self.iterations):
                for begin, end in itertools.pairwise(self._color_starts):
                    plan.append(_record(xpbd.xpbd_solve_color, end - begin,
                                        [*head, begin, state_in.x, self._lambdas], [state_out.x], device))
        plan.append(_record(xpbd.xpbd_finish, n, [particles, state_in.x, dt], [state_out.x, state_out.v],
                            device))
        return plan


def make_solver(model: Model, *, integrator: str = "symplectic_euler", serial: bool | None = None,
                cg_tolerance: float = 1.0e-5, cg_max_iterations: int = 100, xpbd_iterations: int = 8,
                lattice_rows_per_thread: int | None = None, fast_math: bool = False, grid_stride: bool = True,
                **options) -> Solver:
    """The solver for an integrator name: one of ``INTEGRATORS``."""
    euler_only = {"lattice_rows_per_thread": lattice_rows_per_thread is not None, "fast_math": bool(fast_math),
                  "grid_stride": not grid_stride}
    given = [name for name, set_ in euler_only.items() if set_]
    if given and integrator not in EULER_INTEGRATORS:
        raise ConfigurationError(
            f"{', '.join(given)} tune the Euler spring pass only; integrator {integrator!r} does not use it. "
            f"Leave them at their defaults or pick symplectic_euler or explicit_euler"
        )
    if integrator == "xpbd":
        return XPBDSolver(model, xpbd_iterations=xpbd_iterations, serial=serial, **options)
    if integrator in EULER_INTEGRATORS:
        return EulerSolver(model, integrator=integrator, serial=serial,
                           lattice_rows_per_thread=lattice_rows_per_thread, fast_math=fast_math,
                           grid_stride=grid_stride, **options)
    if integrator == "rk4":
        return RK4Solver(model, **options)
    if integrator == "implicit_euler":
        return ImplicitEulerSolver(model, cg_tolerance=cg_tolerance, cg_max_iterations=cg_max_iterations, **options)
    raise ConfigurationError(f"integrator must be one of {list(INTEGRATORS)}, got {integrator!r}")


def _record(kernel, dim, inputs, outputs, device):
    """A recorded launch: its ``launch`` method replays it with the bound arguments."""
    return wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device, record_cmd=True).launch
