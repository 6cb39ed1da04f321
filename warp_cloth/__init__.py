"""warp-cloth: mass-spring cloth handled by robot arms, simulated with NVIDIA Warp.

    import warp_cloth as wc
    cloth = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, material=wc.materials.SEED_TABLE_I,
                          origin=(0, 0, 1.0), plane="xz")
    scene = wc.Scene(cloth, gravity=(0, 0, -9.81), ground=True)
    scene.pin([0])
    sim = wc.Simulator(scene, integrator="symplectic_euler", dt=1e-3, strain_limit=0.1)
    result = sim.run(duration=2.0, fps=30, usd="hang.usd")

Each public name has one home. ``wc.__all__`` holds the core classes and functions (``wc.Cloth``,
``wc.Simulator``, ``wc.search``...); everything else is ``wc.<module>.<name>`` of one of these
public modules (each lists its names in ``__all__``):

| module | what lives there |
|---|---|
| ``assets`` | small example meshes shipped with the package (``path("bowl.obj")``, ``names()``) |
| ``options`` | the option groups (``TimeOptions``, ``SelfContactOptions`` ...) that ``wc.SimOptions`` holds |
| ``materials`` | material presets (``SEED_TABLE_I``, ``COTTON``, ``DENIM``, ``SILK``, ``PRESETS``) |
| ``garments`` | towel, shirt and pants patterns (``towel``, ``shirt``, ``pants``, outlines) |
| ``meshes`` | cloth from a triangle mesh file, mesh export |
| ``colliders`` | rigid obstacles: ``Sphere``, ``Box``, ``Capsule``, ``Mesh``, robot links |
| ``collision`` | the contact passes and ``hashed_pairs`` |
| ``robots`` | kinematic chains, ``UR5``, ``RVM1``, URDF, trajectories |
| ``poses`` | rotation and pose helpers (quaternions, rotation vectors, ``down_pose``) |
| ``tasks`` | ``Hang``, ``Spread``, ``Fold``, ``coverage``, ``run_batch`` |
| ``vision`` | camera, calibration, rendering, run previews, PNG images, comparison, material fitting |
| ``dataset`` | the database of simulated states: ``generate``, ``lookup`` |
| ``diff`` | gradients through a run: ``value_and_grad``, ``PositionLoss``, ``ChamferLoss``, ``KeypointLoss`` |
| ``executors`` | where batches run (in process, Ray) and the shared ``BatchDriver`` |
| ``envs`` | Gymnasium vector environments over batched worlds (``make``: ClothFlatten, ClothFold, ClothDrop, Hang) |
| ``scenefile`` | TOML scene files |
| ``experiments`` | built-in scenes (the seed paper's hanging experiment) |
| ``usd`` | USD export (cloth, arms, colliders, ground) |

The other modules (``cloth``, ``devices``, ``errors``, ``grippers``, ``grasp_search``, ``model``, ``scene``,
``simulator``, ``solver``, ``stability``) hold the names of ``wc.__all__``: use those as ``wc.<name>``.
One deliberate second path: ``wc.UnreachableTarget`` is ``wc.robots.UnreachableTarget`` (the robots
package stands alone and raises it; users catch it from ``wc`` with the other errors).
"""

import os as _os

# In a source checkout, kernels/ and robots/ sit beside this folder (the installed package maps them
# in as warp_cloth.kernels and warp_cloth.robots): let the checkout import them under those names.
_checkout = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if _os.path.isfile(_os.path.join(_checkout, "pyproject.toml")) and _os.path.isfile(
    _os.path.join(_checkout, "kernels", "__init__.py")
) and not _os.path.isdir(_os.path.join(_os.path.dirname(__file__), "kernels")):
    __path__.append(_checkout)

# Warp started quietly (its banner, module-load lines and CUDA-driver warning held back): the rule is in _output.
from . import _output  # noqa: E402

_output.start_warp()

from . import (  # noqa: E402
    assets,
    colliders,
    collision,
    dataset,
    diff,
    envs,
    executors,
    experiments,
    garments,
    materials,
    meshes,
    options,
    poses,
    robots,
    scenefile,
    tasks,
    usd,
    vision,
)
from ._output import set_verbose  # noqa: E402
from .cloth import Cloth  # noqa: E402
from .devices import default_device  # noqa: E402
from .errors import ConfigurationError, SimulationDiverged, WarpClothError  # noqa: E402
from .grasp_search import SearchResult, search  # noqa: E402
from .grippers import Gripper  # noqa: E402
from .materials import Material  # noqa: E402
from .model import Control, Model, State  # noqa: E402
from .options import SimOptions  # noqa: E402
from .robots import UnreachableTarget  # noqa: E402
from .scene import Scene  # noqa: E402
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

# The public modules of the table above, reachable as attributes (wc.vision.Camera, wc.tasks.Hang ...);
# tests/test_public_api.py checks their __all__.
_PUBLIC_MODULES = (assets, colliders, collision, dataset, diff, envs, executors, experiments, garments, materials,
                   meshes, options, poses, robots, scenefile, tasks, usd, vision)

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
    "default_device",
    "make_solver",
    "search",
    "set_verbose",
    "stable_dt",
]
