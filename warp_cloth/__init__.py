"""warp-cloth: mass-spring cloth handled by robot arms, simulated with NVIDIA Warp.

    import warp_cloth as wc
    cloth = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, material=wc.materials.SEED_TABLE_I,
                          origin=(0, 0, 1.0), plane="xz")
    scene = wc.Scene(cloth, gravity=(0, 0, -9.81), ground=True)
    scene.pin([0])
    sim = wc.Simulator(scene, integrator="symplectic_euler", dt=1e-3, strain_limit=0.1)
    result = sim.run(duration=2.0, fps=30, usd="hang.usd")
"""

from . import materials
from .cloth import Cloth
from .errors import ConfigurationError, SimulationDiverged, WarpClothError
from .materials import Material
from .model import Control, Model, State
from .scene import Scene
from .simulator import RunResult, Simulator
from .solver import EulerSolver

__version__ = "0.1.0"

__all__ = [
    "Cloth",
    "ConfigurationError",
    "Control",
    "EulerSolver",
    "Material",
    "Model",
    "RunResult",
    "Scene",
    "SimulationDiverged",
    "Simulator",
    "State",
    "WarpClothError",
    "materials",
]
