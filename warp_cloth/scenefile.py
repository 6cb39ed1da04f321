"""Scene files (TOML): a cloth and its material, the world, an optional robot task, solver and run options.

    [cloth]   kind = "grid" | "towel" | "shirt" | "pants" | "mesh", and that kind's sizes;
              material = a preset name or a table of Material fields
    [world]   gravity, ground, ground_height, ground_friction, wind, pins (indices or point names)
    [task]    kind = "hang" | "spread" | "fold", and that task's options; the UR5 arms stand beside the
              grasp points, or at bases = [[x, y, z, yaw], ...] (one per gripper)
    [solver]  any Simulator option (warp_cloth.options), by its flat name (strain_limit = 0.05) or its
              group and field (strain_limiting.tau = 0.05, or a [solver.strain_limiting] table);
              "none" stands for Python's None (strain_limit = "none" turns strain limiting off)
    [[colliders]]  kind = "sphere" | "box" | "capsule" | "mesh", that shape's fields (center, radius,
              half_extents, rotation, p0, p1, path) and friction, static_friction, name; one table each
    [run]     duration, fps

Unknown sections and keys are rejected with the ones allowed. The built-in scenes ship as such
files in ``warp_cloth/scenes``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import colliders, garments, tasks
from .cloth import Cloth
from .errors import ConfigurationError
from .materials import PRESETS, Material
from .options import SimOptions, flatten, lookup
from .scene import Scene

__all__ = ["BUILTIN_DIRECTORY", "SceneFile", "builtin_scene_files", "describe", "load_scene_file"]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

BUILTIN_DIRECTORY = Path(__file__).parent / "scenes"
_CLOTH_KEYS = {
    "grid": {"nx", "ny", "spacing", "plane", "origin", "particle_mass"},
    "towel": {"width", "height", "spacing", "plane", "origin"},
    "shirt": {"spacing", "layers", "layer_gap", "plane", "origin", "body_width", "body_length", "armhole",
              "sleeve_length", "cuff_width", "sleeve_drop", "neck_width", "neck_depth"},
    "pants": {"spacing", "layers", "layer_gap", "plane", "origin", "waist_width", "length", "rise", "leg_width"},
    "mesh": {"path", "quads"},
}
_WORLD_KEYS = {"gravity", "ground", "ground_height", "ground_friction", "wind", "pins"}
_COMMON_TASK_KEYS = {"table_height", "hold", "arm_height", "bases", "table", "arm_colliders"}
_TASK_KEYS = {
    "hang": {"grasp", "height", "speed"} | _COMMON_TASK_KEYS,
    "spread": {"grasps", "span", "speed", "slack"} | _COMMON_TASK_KEYS,
    "fold": {"grasps", "targets", "speed"} | _COMMON_TASK_KEYS,
}
_COMMON_COLLIDER_KEYS = {"friction", "static_friction", "name"}
_COLLIDER_KEYS = {
    "sphere": (colliders.Sphere, {"center", "radius"}),
    "box": (colliders.Box, {"center", "half_extents", "rotation"}),
    "capsule": (colliders.Capsule, {"p0", "p1", "radius"}),
    "mesh": (colliders.Mesh, {"path"}),
}
_RUN_KEYS = {"duration", "fps"}


@dataclass
class SceneFile:
    """What a scene file describes: ``scene`` (or ``task``), solver options and run options.

    ``solver`` maps the [solver] table's options, checked, to their flat names (``Simulator(scene,
    **solver)``); ``options`` is the same as a SimOptions.
    """

    scene: Scene
    task: object | None = None
    solver: dict = field(default_factory=dict)
    run: dict = field(default_factory=dict)
    source: str = ""
    task_table: dict = field(default_factory=dict)
    colliders: list = field(default_factory=list)
    cloth: object = None
    """The cloth as the file builds it (a task lays its own copy on the table)."""

    @property
    def options(self) -> SimOptions:
        """The [solver] table as a SimOptions (the defaults where the file is silent)."""
        return SimOptions.from_values(self.solver)

    def task_factory(self):
        """A callable building this file's task afresh with some options changed (``grasp="top_left"``),
        for ``wc.search``; each call gives a new task with its own arms and grippers."""
        if self.task is None:
            raise ConfigurationError(f"scene file {self.source} has no [task]: there is nothing to search over")
        base = Path(self.source).parent

        def make(**overrides):
            task = _task({**self.task_table, **overrides}, self.cloth)
            for entry in self.colliders:
                task.scene.add_collider(_collider(entry, base))
            return task

        return make


def _check_keys(where: str, table, allowed: set) -> dict:
    if not isinstance(table, dict):
        raise ConfigurationError(f"scene file: [{where}] must be a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigurationError(f"scene file: unknown key(s) {unknown} in [{where}]; allowed: {sorted(allowed)}")
    return dict(table)


def _solver(table) -> dict:
    """The [solver] table checked by the options' own Specs, as flat name -> value.

    Keys are flat names or GROUP.FIELD (TOML's dotted keys and [solver.GROUP] tables both arrive as a
    nested table); each error names the key as the file writes it.
    """
    if not isinstance(table, dict):
        raise ConfigurationError("scene file: [solver] must be a table")
    where = " in the scene file's [solver] table"
    checked = {}
    for key, value in flatten(table):
        found = lookup(key, where)
        label = f"scene file: [solver] {key}"
        if found.flat in checked:
            raise ConfigurationError(f"{label} sets {found.key} again: give it once")
        checked[found.flat] = found.spec.check(label, value)
    return checked


def _material(value) -> Material:
    if isinstance(value, str):
        if value not in PRESETS:
            raise ConfigurationError(f"scene file: [cloth] material {value!r} is not a preset; use one of "
                                     f"{sorted(PRESETS)} or a table of Material fields")
        return PRESETS[value]
    fields = set(Material.__dataclass_fields__)
    return Material(**_check_keys("cloth.material", value, fields))


def _cloth(table: dict, base: Path) -> Cloth:
    kind = table.pop("kind", None)
    if kind not in _CLOTH_KEYS:
        raise ConfigurationError(f"scene file: [cloth] kind must be one of {sorted(_CLOTH_KEYS)}, got {kind!r}")
    material = _material(table.pop("material", "cotton"))
    name = table.pop("name", kind)
    options = _check_keys(f"cloth ({kind})", table, _CLOTH_KEYS[kind])
    if kind == "grid":
        return Cloth.grid(material=material, name=name, **options)
    if kind == "towel":
        return garments.towel(material=material, name=name, **options)
    if kind == "shirt":
        return garments.shirt(material=material, name=name, **options)
    if kind == "pants":
        return garments.pants(material=material, name=name, **options)
    path = Path(options.pop("path", ""))
    return Cloth.from_mesh(path if path.is_absolute() else base / path, material=material, name=name, **options)


def _collider(table, base: Path):
    if not isinstance(table, dict):
        raise ConfigurationError("scene file: each [[colliders]] entry must be a table")
    table = dict(table)
    kind = table.pop("kind", None)
    if kind not in _COLLIDER_KEYS:
        raise ConfigurationError(
            f"scene file: [[colliders]] kind must be one of {sorted(_COLLIDER_KEYS)}, got {kind!r}")
    shape, keys = _COLLIDER_KEYS[kind]
    options = _check_keys(f"colliders ({kind})", table, keys | _COMMON_COLLIDER_KEYS)
    if kind == "mesh":
        path = Path(options.pop("path", ""))
        return shape(path if path.is_absolute() else base / path, **options)
    return shape(**options)


def _task(table: dict, cloth: Cloth):
    kind = table.pop("kind", None)
    if kind not in _TASK_KEYS:
        raise ConfigurationError(f"scene file: [task] kind must be one of {sorted(_TASK_KEYS)}, got {kind!r}")
    options = _check_keys(f"task ({kind})", table, _TASK_KEYS[kind])
    if kind == "hang":
        return tasks.Hang(cloth, **options)
    if kind == "spread":
        slack = float(options.pop("slack", 0.6))
        grasps = tuple(options.get("grasps", ("bottom_left", "bottom_right")))
        a, b = (cloth.positions[cloth.indices(g)[0]].astype(np.float64) for g in grasps)
        direction = (b - a) / np.linalg.norm(b - a)
        x = cloth.positions.astype(np.float64)
        along = (x - a) @ direction
        start = x - np.outer((1.0 - slack) * along, direction)  # squeeze the cloth along the pull
        return tasks.Spread(cloth, start_positions=start, **options)
    return tasks.Fold(cloth, **options)


def load_scene_file(path, *, cloth_overrides: dict | None = None) -> SceneFile:
    """Read a TOML scene file (a path, or a built-in scene's name) into a scene or task.

    ``cloth_overrides`` replaces keys of the [cloth] table (the CLI's --spacing and --layers).
    """
    path = Path(path)
    if not path.suffix and (BUILTIN_DIRECTORY / f"{path}.toml").is_file():
        path = BUILTIN_DIRECTORY / f"{path}.toml"
    if not path.is_file():
        raise ConfigurationError(f"scene file {path} does not exist")
    try:
        document = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise ConfigurationError(f"scene file {path} is not valid TOML: {error}") from None
    _check_keys("top level", document, {"cloth", "world", "task", "solver", "run", "colliders"})
    if "cloth" not in document:
        raise ConfigurationError(f"scene file {path} has no [cloth] section")
    cloth = _cloth({**document["cloth"], **(cloth_overrides or {})}, path.parent)
    world = _check_keys("world", document.get("world", {}), _WORLD_KEYS)
    solver = _solver(document.get("solver", {}))
    run = _check_keys("run", document.get("run", {}), _RUN_KEYS)
    entries = document.get("colliders", [])
    if not isinstance(entries, list):
        raise ConfigurationError("scene file: colliders must be an array of tables ([[colliders]])")
    obstacles = [_collider(entry, path.parent) for entry in entries]
    if "task" in document:
        if world:
            raise ConfigurationError("scene file: a [task] lays the cloth on its own table; leave out [world]")
        task = _task(dict(document["task"]), cloth)
        for obstacle in obstacles:
            task.scene.add_collider(obstacle)
        return SceneFile(task.scene, task, solver, run, str(path), dict(document["task"]), list(entries), cloth)
    pins = world.pop("pins", [])
    scene = Scene(cloth, colliders=obstacles, **world)
    if pins:
        scene.pin(pins)
    return SceneFile(scene, None, solver, run, str(path), cloth=cloth)


def builtin_scene_files() -> dict:
    """Built-in scene name -> its TOML file."""
    return {p.stem: p for p in sorted(BUILTIN_DIRECTORY.glob("*.toml"))}


def describe(path) -> str:
    """A scene file's leading comment, as one line."""
    lines = []
    for line in Path(path).read_text().splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("# ").strip())
    return " ".join(lines)
