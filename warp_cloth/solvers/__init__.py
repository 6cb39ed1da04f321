"""Solvers: ``step(state_in, state_out, control, dt)`` schedules the kernels of one step.

One module per integrator family (``euler``, ``rk4``, ``implicit``, ``xpbd``) on the shared
``base.Solver``; ``make_solver`` picks one by name.
"""

from __future__ import annotations

from ..errors import ConfigurationError
from ..model import Model
from .base import EULER_INTEGRATORS, INTEGRATORS, SPRING_KERNELS, Solver
from .euler import EulerSolver
from .implicit import ImplicitEulerSolver
from .rk4 import RK4Solver
from .xpbd import XPBDSolver

__all__ = [
    "EULER_INTEGRATORS",
    "INTEGRATORS",
    "SPRING_KERNELS",
    "EulerSolver",
    "ImplicitEulerSolver",
    "RK4Solver",
    "Solver",
    "XPBDSolver",
    "make_solver",
]


def make_solver(model: Model, *, integrator: str = "symplectic_euler", strain_limit: float | None = 0.1,
                strain_limit_iterations: int = 8, spring_kernel: str = "auto", serial: bool | None = None,
                fast_math: bool = False, grid_stride: bool = True, cg_tolerance: float = 1.0e-5,
                cg_max_iterations: int = 100, xpbd_iterations: int = 8, contacts=None,
                fused: bool | None = None) -> Solver:
    """The solver for an integrator name: one of ``INTEGRATORS``.

    strain_limit, strain_limit_iterations, spring_kernel, contacts: every solver's (see ``Solver``).
    serial: the Euler spring pass, XPBD's sweeps and implicit Euler's CG in one in-order thread
        (None: on the CPU). fast_math, grid_stride: builds of the Euler spring pass (``EulerSolver``).
    cg_tolerance, cg_max_iterations: implicit Euler's CG. xpbd_iterations: XPBD's sweeps per step.
    fused: Euler's fused CPU steps (``EulerSolver``): True, False or None (auto).
    """
    given = [name for name, set_ in (("fast_math", bool(fast_math)), ("grid_stride", not grid_stride)) if set_]
    if given and integrator not in EULER_INTEGRATORS:
        raise ConfigurationError(
            f"{', '.join(given)} tune the Euler spring pass only; integrator {integrator!r} does not use it. "
            f"Leave them at their defaults or pick symplectic_euler or explicit_euler"
        )
    if fused is True and integrator not in EULER_INTEGRATORS:
        raise ConfigurationError(f"fused_steps=True fuses symplectic_euler and explicit_euler steps; integrator "
                                 f"{integrator!r} has none: leave fused_steps unset (auto) or False")
    if spring_kernel == "lattice_tiles" and integrator not in EULER_INTEGRATORS:
        raise ConfigurationError(f"spring_kernel='lattice_tiles' is the Euler spring pass; integrator {integrator!r} "
                                 f"does not use it: pick 'lattice' (or 'auto') or symplectic_euler / explicit_euler")
    common = {"strain_limit": strain_limit, "strain_limit_iterations": strain_limit_iterations,
              "spring_kernel": spring_kernel, "contacts": contacts}
    if integrator == "xpbd":
        return XPBDSolver(model, xpbd_iterations=xpbd_iterations, serial=serial, **common)
    if integrator in EULER_INTEGRATORS:
        return EulerSolver(model, integrator=integrator, serial=serial, fast_math=fast_math, grid_stride=grid_stride,
                           fused=fused, **common)
    if integrator == "rk4":
        return RK4Solver(model, **common)
    if integrator == "implicit_euler":
        return ImplicitEulerSolver(model, cg_tolerance=cg_tolerance, cg_max_iterations=cg_max_iterations,
                                   serial=serial, **common)
    raise ConfigurationError(f"integrator must be one of {list(INTEGRATORS)}, got {integrator!r}")
