"""The solvers' old address: re-exports ``warp_cloth.solvers`` (``from .solver import INTEGRATORS, make_solver``)."""

from .solvers import (
    EULER_INTEGRATORS,
    INTEGRATORS,
    SPRING_KERNELS,
    EulerSolver,
    ImplicitEulerSolver,
    RK4Solver,
    Solver,
    XPBDSolver,
    make_solver,
)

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
