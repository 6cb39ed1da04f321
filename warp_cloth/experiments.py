"""Built-in scenes: the seed paper's hanging experiment."""

from . import garments
from .cloth import Cloth
from .errors import ConfigurationError
from .materials import SEED_TABLE_I
from .scene import Scene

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


GARMENT_HANG_HEIGHT = 1.5  # [m] height of the held points above the floor


def garment_hanging_scene(garment: str, *, spacing: float = 0.04, layers: int = 2) -> Scene:
    """A garment held at two points 1.5 m above the floor: a towel by its top corners, a shirt by
    its shoulders (both layers), pants by the waist corners (both layers)."""
    if garment == "towel":
        cloth = garments.towel(spacing=spacing, plane="xz", origin=(0.0, 0.0, GARMENT_HANG_HEIGHT - 0.4))
        held = ["top_left", "top_right"]
    elif garment == "shirt":
        cloth = garments.shirt(spacing, layers=layers, origin=(0.0, 0.0, GARMENT_HANG_HEIGHT - 0.7))
        held = ["left_shoulder", "right_shoulder"]
    elif garment == "pants":
        cloth = garments.pants(spacing, layers=layers, origin=(0.0, 0.0, GARMENT_HANG_HEIGHT - 1.0))
        held = ["waist_left", "waist_right"]
    else:
        raise ConfigurationError(f"garment must be one of {GARMENTS}, got {garment!r}")
    if layers == 2 and garment != "towel":
        held += [f"{name}_back" for name in held]
    scene = Scene(cloth, gravity=(0.0, 0.0, -9.81), ground=True, ground_height=0.0)
    scene.pin(held)
    return scene


GARMENTS = ("towel", "shirt", "pants")

