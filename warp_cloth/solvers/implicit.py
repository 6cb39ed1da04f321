"""Backward Euler linearised once per step (Baraff and Witkin 1998), solved by conjugate gradients.

Each recorded plan owns what its solve reads: the solver's warp.optim CG (the GPU's way, its
buffers allocated once) run with a matrix-free operator bound to that plan's dt and control, or
one serial launch (the CPU's way) with dt among its arguments. Alternating dt values on one solver therefore solves each
step with its own dt.
"""

from __future__ import annotations

import inspect

import warp as wp

from ..errors import ConfigurationError
from ..kernels import implicit, strain_limit
from ..model import Control, Model, State
from .base import Solver

__all__ = ["ImplicitEulerSolver"]


class ImplicitEulerSolver(Solver):
    """Backward Euler linearised once per step (Baraff and Witkin 1998), solved by conjugate gradients.

    Args (beyond Solver's):
        cg_tolerance: relative residual at which CG stops.
        cg_max_iterations: the most CG iterations per step.
        serial: the whole CG in one single-thread launch that stops at the tolerance (None: on
            the CPU), or warp.optim's CG (on CUDA inside the frame's graph, with device-side
            convergence checks where the driver supports conditional graphs, else always
            ``cg_max_iterations``).

    ``last_cg_iterations()`` tells how many iterations the last step used. Each solve starts
    from dv = 0. The system uses the CSR adjacency (any topology).
    """

    integrator = "implicit_euler"

    def __init__(self, model: Model, *, cg_tolerance: float = 1.0e-5, cg_max_iterations: int = 100,
                 serial: bool | None = None, **options):
        if not (isinstance(cg_tolerance, (int, float)) and 0.0 < cg_tolerance < 1.0):
            raise ConfigurationError(f"cg_tolerance must be a number in (0, 1), got {cg_tolerance!r}")
        if isinstance(cg_max_iterations, bool) or not isinstance(cg_max_iterations, int) or cg_max_iterations < 1:
            raise ConfigurationError(f"cg_max_iterations must be an integer >= 1, got {cg_max_iterations!r}")
        super().__init__(model, **options)
        self.cg_tolerance = float(cg_tolerance)
        self.cg_max_iterations = cg_max_iterations
        self._x_linear = self._scratch()  # positions the system is linearised at
        self._rhs = self._scratch()
        self._inv_diagonal = self._scratch()
        self._dv = self._scratch()
        self._last = None  # what the last warp.optim solve returned (its iteration count)
        self.serial = model.device.is_cpu if serial is None else bool(serial)
        if self.serial:
            # One single-thread launch runs the whole CG (Warp's CG launches a dozen kernels per iteration).
            self._cg_scratch = [self._scratch() for _ in range(4)]
            self._iterations = wp.zeros(1, dtype=int, device=model.device)
        else:
            from warp.optim import linear

            # No graph of its own (it runs inside the frame's): use_graph since Warp 1.20, use_cuda_graph before.
            flag = "use_graph" if "use_graph" in inspect.signature(linear.cg).parameters else "use_cuda_graph"
            no_graph = {flag: False}
            # Its buffers are allocated here, once; each plan runs it with that plan's own operator.
            self._cg = linear.cg(
                self._operator(_no_plan), self._rhs, self._dv, tol=self.cg_tolerance, maxiter=cg_max_iterations,
                M=linear.aslinearoperator(self._inv_diagonal), check_every=0, run=False, **no_graph,
            )

    def last_cg_iterations(self) -> int:
        """CG iterations of the last step (synchronises on CUDA)."""
        if self.serial:
            return int(self._iterations.numpy()[0])
        if self._last is None:
            return 0
        iterations = self._last[0]
        return int(iterations.numpy()[0]) if isinstance(iterations, wp.array) else int(iterations)

    def _operator(self, matvec):
        from warp.optim import linear  # only users of the parallel CG need it

        n = self.model.particle_count
        return linear.LinearOperator((3 * n, 3 * n), wp.mat33, self.model.device, matvec=matvec)

    def _optim_solve(self, control: Control, dt: float):
        """The CG solve of one plan: the solver's warp.optim CG on an operator bound to this dt and control."""
        model = self.model

        def matvec(u, y, z, alpha, beta):
            implicit.multiply_system(model.adjacency, model.particles, self._x_linear, control.inputs, dt, u, y,
                                     float(alpha), float(beta), z)

        operator = self._operator(matvec)

        def solve():
            # Start from zero each step: warm-started from the last dv, Warp's CG stopped after 0
            # iterations on a guess that was 5e-5 off (above the 1e-5 tolerance), which made the
            # scheme gain energy like an explicit one.
            self._dv.zero_()
            self._last = self._cg(A=operator)

        solve.launch_name = "implicit_cg"
        return solve

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        model = self.model
        springs, particles, c = model.adjacency, model.particles, control.inputs
        if self.serial:
            solve = implicit.solve_system_serial(
                springs, particles, state_in.x, c, dt, self._rhs, self._inv_diagonal, self.cg_tolerance,
                self.cg_max_iterations, self._cg_scratch, self._dv, self._iterations, record=True)
        else:
            solve = self._optim_solve(control, dt)
        return [
            strain_limit.save_positions(state_in.x, self._x_linear, record=True),
            implicit.implicit_system(springs, particles, state_in.x, state_in.v, c, dt, self._rhs,
                                     self._inv_diagonal, record=True),
            solve,
            implicit.finish_implicit(particles, state_in.x, state_in.v, c, self._dv, dt, state_out.x, state_out.v,
                                     record=True),
        ]


def _no_plan(u, y, z, alpha, beta):
    raise RuntimeError("implicit Euler's CG runs with the operator of a recorded plan (ImplicitEulerSolver._record)")
