"""The solvers' old address: re-exports ``warp_cloth.solvers`` (``from .solver import INTEGRATORS, make_solver``)."""

from .solvers import *  # noqa: F403
from .solvers import __all__  # noqa: F401
