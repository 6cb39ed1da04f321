"""Built-in scenes: the seed paper's hanging experiment."""

from .cloth import Cloth
from .errors import ConfigurationError
from .materials import SEED_TABLE_I
from .scene import Scene

__all__ = [
    "GARMENTS", "SEED_HANG_HEIGHT", "SEED_NX", "SEED_NY", "SEED_SPACING", "garment_hanging_scene",
    "seed_hanging_scene", "two_corner_scene",
]

SEED_NX, SEED_NY, SEED_SPACING = 10, 5, 0.08  # the paper's 10 x 5 cloth, points 80 mm apart
SEED_HANG_HEIGHT = 1.0  # [m] the held corner's height above the table


def seed_hanging_scene() -> Scene:
    """The Table I cloth held by one corner 1 m above the table, hanging in the xz plane.

    It starts as a flat vertical sheet from its top row; held only by corner 0, it swings into the
    corner-hung shape the paper compares with the camera image. (Lifting it from the table with a
    robot arm replaces the fixed pin once the robot layer lands.)
    """
    cloth = Cloth.grid(nx=SEED_NX, ny=SEED_NY, spacing=SEED_SPACING, material=SEED_TABLE_I,
                       origin=(0.0, 0.0, SEED_HANG_HEIGHT), plane="xz", name="towel")
    scene = Scene(cloth, gravity=(0.0, 0.0, -9.81), ground=True, ground_height=0.0)
    scene.pin([0])
    return scene


GARMENTS = ("towel", "shirt", "pants")


def garment_hanging_scene(garment: str, *, spacing: float | None = None, layers: int | None = None) -> Scene:
    """A garment hung by two points 1.5 m up: the built-in scene file of that name.

    A towel hangs by its top corners, a shirt by its shoulders and pants by the waist corners
    (both layers). ``spacing`` and ``layers`` override the file's.
    """
    from .scenefile import load_scene_file

    if garment not in GARMENTS:
        raise ConfigurationError(f"garment must be one of {GARMENTS}, got {garment!r}")
    overrides = {k: v for k, v in (("spacing", spacing), ("layers", layers)) if v is not None}
    return load_scene_file(garment, cloth_overrides=overrides).scene


def two_corner_scene(material, *, nx: int = 6, ny: int = 5, spacing: float = 0.05) -> Scene:
    """A cloth of ``material`` hung by its two top corners, 1 m up (the material-fitting example)."""
    cloth = Cloth.grid(nx=nx, ny=ny, spacing=spacing, material=material, origin=(0.0, 0.0, 1.0), plane="xz")
    return Scene(cloth).pin([0, nx - 1])
