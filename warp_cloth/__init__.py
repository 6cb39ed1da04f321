"""warp-cloth: mass-spring cloth handled by robot arms, simulated with NVIDIA Warp.

    import warp_cloth as wc
    cloth = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, material=wc.materials.SEED_TABLE_I,
                          origin=(0, 0, 1.0), plane="xz")
    scene = wc.Scene(cloth, gravity=(0, 0, -9.81), ground=True)
    scene.pin([0])
    sim = wc.Simulator(scene, integrator="symplectic_euler", dt=1e-3, strain_limit=0.1)
    result = sim.run(duration=2.0, fps=30, usd="hang.usd")
"""

import os as _os

# In a source checkout, kernels/ and robots/ sit beside this folder (the installed package maps them
# in as warp_cloth.kernels and warp_cloth.robots): let the checkout import them under those names.
_checkout = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if _os.path.isfile(_os.path.join(_checkout, "pyproject.toml")) and _os.path.isfile(
    _os.path.join(_checkout, "kernels", "__init__.py")
) and not _os.path.isdir(_os.path.join(_os.path.dirname(__file__), "kernels")):
    __path__.append(_checkout)

from . import camera, colliders, collision, dataset, garments, grippers, materials, options, robots, tasks  # noqa: E402
from .camera import compare  # noqa: E402
from .cloth import Cloth  # noqa: E402
from .errors import ConfigurationError, SimulationDiverged, WarpClothError  # noqa: E402
from .grippers import Gripper  # noqa: E402
from .materials import Material  # noqa: E402
from .model import Control, Model, State  # noqa: E402
from .options import SimOptions  # noqa: E402
from .robots import UnreachableTarget  # noqa: E402
from .scene import Scene  # noqa: E402
from .search import SearchResult, search  # noqa: E402
from .simulator import RunResult, Simulator, stable_dt  # noqa: E402
from .solver import (  # noqa: E402
    INTEGRATORS,
    EulerSolver,
    ImplicitEulerSolver,
    RK4Solver,
    Solver,
    XPBDSolver,
    make_solver,
)
from .stability import StableStep  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "INTEGRATORS",
    "Cloth",
    "ConfigurationError",
    "Control",
    "EulerSolver",
    "Gripper",
    "ImplicitEulerSolver",
    "Material",
    "Model",
    "RK4Solver",
    "RunResult",
    "Scene",
    "SearchResult",
    "SimOptions",
    "SimulationDiverged",
    "Simulator",
    "Solver",
    "StableStep",
    "State",
    "UnreachableTarget",
    "WarpClothError",
    "XPBDSolver",
    "camera",
    "colliders",
    "collision",
    "compare",
    "dataset",
    "garments",
    "grippers",
    "make_solver",
    "materials",
    "options",
    "robots",
    "search",
    "stable_dt",
    "tasks",
]
