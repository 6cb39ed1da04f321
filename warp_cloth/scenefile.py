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

Unknown sections and keys are rejected with the ones allowed, and every value is checked
(warp_cloth.scenefile_keys) before anything is built: an error is a ConfigurationError naming the
file, the section and the key as the file writes them (``[[colliders]] 2: radius must be a number
> 0 [m], got "big"``; colliders are counted from 1), never a raw Python error. The built-in scenes ship as such
files in ``warp_cloth/scenes``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import colliders, garments, tasks
from ._validate import Spec
from .cloth import Cloth
from .errors import ConfigurationError
from .materials import PRESETS, Material
from .options import SimOptions, flatten, lookup
from .robots import KinematicsError
from .scene import Scene
from .scenefile_keys import (
    CLOTH_KEYS,
    COLLIDER_KEYS,
    COLLIDER_REQUIRED,
    RUN_KEYS,
    TASK_KEYS,
    WORLD_KEYS,
    check,
    material_keys,
    toml_value,
)

__all__ = ["BUILTIN_DIRECTORY", "SceneFile", "SceneTaskFactory", "builtin_scene_files", "check_task_value", "describe",
           "load_scene_file"]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

BUILTIN_DIRECTORY = Path(__file__).parent / "scenes"
_COLLIDER_SHAPES = {"sphere": colliders.Sphere, "box": colliders.Box, "capsule": colliders.Capsule,
                    "mesh": colliders.Mesh}
_SECTIONS = ("cloth", "world", "task", "solver", "run", "colliders")
# What a constructor may raise for a value the checks above let through (a shirt whose sizes do not fit, an
# unreachable grasp, a missing mesh file): reported with the section it came from.
_BUILD_ERRORS = (ConfigurationError, KinematicsError, ValueError, TypeError, KeyError, IndexError, OSError)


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

    cloth_table: dict = field(default_factory=dict)
    """The [cloth] table as the cloth was built from it (overrides applied), for ``task_factory``."""

    def task_factory(self) -> SceneTaskFactory:
        """A callable building this file's task afresh with some options changed (``grasp="top_left"``),
        for ``wc.search``; each call gives a new task with its own arms and grippers. It holds only the
        file's data, so it pickles (a Ray worker builds its tasks itself)."""
        if self.task is None:
            raise ConfigurationError(f"scene file {self.source} has no [task]: there is nothing to search over")
        return SceneTaskFactory(self.source, self.cloth_table, self.task_table, self.colliders)


class SceneTaskFactory:
    """A scene file's task as a picklable callable: ``factory(**overrides)`` builds the [task] on the file's
    cloth, with its [[colliders]], and ``overrides`` replacing [task] keys.

    It holds the file's tables (plain TOML data) and its path (mesh paths are read relative to it);
    the cloth is built at the first call in each process and shared by the tasks built there (a task
    lays its own copy on the table), so a Ray worker never receives a built object.
    """

    def __init__(self, source: str, cloth_table: dict, task_table: dict, colliders: list):
        self.source = str(source)
        self.cloth_table = dict(cloth_table)
        self.task_table = dict(task_table)
        self.colliders = list(colliders)
        self._cloth = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_cloth": None}  # built where it is used

    def __repr__(self) -> str:
        return f"SceneTaskFactory({self.source!r})"

    def __call__(self, **overrides):
        base = Path(self.source).parent
        with _InFile(self.source):
            if self._cloth is None:
                # Overrides the loader dropped (a lay-flat plane on a mesh) are dropped again; the rest passed.
                self._cloth = _cloth(dict(self.cloth_table), base, dict.fromkeys(self.cloth_table))
            task = _task({**self.task_table, **overrides}, self._cloth)
            for number, entry in enumerate(self.colliders, start=1):
                task.scene.add_collider(_collider(entry, base, number))
        return task


class _InFile:
    """Prefix a ConfigurationError raised inside with ``scene file PATH: ``."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        return self

    def __exit__(self, kind, error, trace):
        if isinstance(error, ConfigurationError) and not str(error).startswith("scene file "):
            raise ConfigurationError(f"scene file {self.path}: {error}") from error
        return False


def _built(where: str, make, *args, **kwargs):
    """``make(*args, **kwargs)``, its errors as ConfigurationError naming the section ``where``."""
    try:
        return make(*args, **kwargs)
    except _BUILD_ERRORS as error:
        text = str(error) if isinstance(error, ConfigurationError) else f"{type(error).__name__}: {error}"
        raise ConfigurationError(f"{where}: {text}") from error


def _check_keys(where: str, table, allowed) -> dict:
    if not isinstance(table, dict):
        raise ConfigurationError(f"[{where}] must be a table, got {toml_value(table)}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ConfigurationError(f"unknown key(s) {unknown} in [{where}]; allowed: {sorted(allowed)}")
    return dict(table)


def _checked(where: str, table: dict, rules: dict, cloth=None) -> dict:
    """Every key of ``table`` checked by its rule, named ``where key``."""
    return {key: check(f"{where} {key}", rules[key], value, cloth) for key, value in table.items()}


def _kind(where: str, table: dict, kinds) -> str:
    kind = table.pop("kind", None)
    if kind is None:
        raise ConfigurationError(f"{where} needs a kind: one of {', '.join(sorted(kinds))}")
    if kind not in kinds:
        raise ConfigurationError(f"{where} kind must be one of {', '.join(sorted(kinds))}, got {toml_value(kind)}")
    return kind


def _solver(table) -> dict:
    """The [solver] table checked by the options' own Specs, as flat name -> value.

    Keys are flat names or GROUP.FIELD (TOML's dotted keys and [solver.GROUP] tables both arrive as a
    nested table); each error names the key as the file writes it.
    """
    if not isinstance(table, dict):
        raise ConfigurationError(f"[solver] must be a table, got {toml_value(table)}")
    where = " in the scene file's [solver] table"
    checked = {}
    for key, value in flatten(table):
        found = lookup(key, where)
        label = f"[solver] {key}"
        if found.flat in checked:
            raise ConfigurationError(f"{label} sets {found.key} again: give it once")
        checked[found.flat] = found.spec.check(label, value)
    return checked


def _material(value) -> Material:
    if isinstance(value, str):
        if value not in PRESETS:
            raise ConfigurationError(f"[cloth] material {toml_value(value)} is not a preset; use one of "
                                     f"{sorted(PRESETS)} or a table of Material fields")
        return PRESETS[value]
    rules, required = material_keys()
    table = _check_keys("cloth.material", value, rules)
    missing = [name for name in required if name not in table]
    if missing:
        optional = ", ".join(sorted(set(rules) - set(required)))
        raise ConfigurationError(f"[cloth.material] lacks {', '.join(missing)}: a material table gives "
                                 f"{', '.join(required)} (and may give {optional})")
    return _built("[cloth.material]", Material, **_checked("[cloth.material]", table, rules))


def _cloth(table: dict, base: Path, labels: dict) -> Cloth:
    kind = _kind("[cloth]", table, CLOTH_KEYS)
    material = _material(table.pop("material", "cotton"))
    name = check("[cloth] name", Spec(str), table.pop("name", kind))
    for key in sorted(set(labels) - set(CLOTH_KEYS[kind])):  # a flag that names a key this kind lacks
        if labels[key] is not None:
            raise ConfigurationError(f"{labels[key]} does not apply to a {kind} cloth")
        table.pop(key, None)
    options = _checked("[cloth]", _check_keys(f"cloth ({kind})", table, CLOTH_KEYS[kind]), CLOTH_KEYS[kind])
    for key, label in labels.items():
        if label is not None and key in options:
            check(label, CLOTH_KEYS[kind][key], options[key])
    make = {"grid": Cloth.grid, "towel": garments.towel, "shirt": garments.shirt, "pants": garments.pants}
    if kind in make:
        if kind == "grid" and ("nx" not in options or "ny" not in options or "spacing" not in options):
            raise ConfigurationError("[cloth] kind = \"grid\" needs nx, ny and spacing")
        return _built("[cloth]", make[kind], material=material, name=name, **options)
    if "path" not in options:
        raise ConfigurationError("[cloth] kind = \"mesh\" needs a path")
    path = Path(options.pop("path"))
    path = path if path.is_absolute() else base / path
    if not path.is_file():
        raise ConfigurationError(f"[cloth] path: no mesh file {path}")
    return _built("[cloth]", Cloth.from_mesh, path, material=material, name=name, **options)


def _collider(table, base: Path, number: int):
    where = f"[[colliders]] {number}"
    if not isinstance(table, dict):
        raise ConfigurationError(f"{where} must be a table, got {toml_value(table)}")
    table = dict(table)
    kind = _kind(where, table, COLLIDER_KEYS)
    rules = COLLIDER_KEYS[kind]
    unknown = sorted(set(table) - set(rules))
    if unknown:
        raise ConfigurationError(f"{where}: unknown key(s) {unknown} for a {kind}; allowed: {sorted(rules)}")
    missing = [key for key in COLLIDER_REQUIRED[kind] if key not in table]
    if missing:
        raise ConfigurationError(f"{where}: a {kind} needs {' and '.join(missing)}")
    options = {key: check(f"{where}: {key}", rules[key], value) for key, value in table.items()}
    if kind == "mesh":
        path = Path(options.pop("path"))
        path = path if path.is_absolute() else base / path
        if not path.is_file():
            raise ConfigurationError(f"{where}: path: no mesh file {path}")
        return _built(where, _COLLIDER_SHAPES[kind], path, **options)
    return _built(where, _COLLIDER_SHAPES[kind], **options)


def _task(table: dict, cloth: Cloth, labels: dict | None = None):
    """The [task] table as a task on ``cloth``; ``labels`` names keys given elsewhere (``--vary speed``)."""
    table = dict(table)
    kind = _kind("[task]", table, TASK_KEYS)
    rules = TASK_KEYS[kind]
    table = _check_keys(f"task ({kind})", table, rules)
    options = {key: check((labels or {}).get(key, f"[task] {key}"), rules[key], value, cloth)
               for key, value in table.items()}
    if kind == "hang":
        return _built("[task]", tasks.Hang, cloth, **options)
    grasps = options.get("grasps", ["bottom_left", "bottom_right"])
    ids = [int(i) for i in _built("[task] grasps", cloth.indices, grasps)]
    if len(set(ids)) != len(ids):
        raise ConfigurationError(f"[task] grasps {toml_value(grasps)} names one particle twice")
    if kind == "fold" and len(options.get("targets", ["top_left", "top_right"])) != len(grasps):
        raise ConfigurationError(f"[task] targets must give one target per grasp ({len(grasps)}), "
                                 f"got {toml_value(options['targets'])}")
    if kind == "spread":
        slack = float(options.pop("slack", 0.6))
        a, b = (cloth.positions[i].astype(np.float64) for i in ids)
        direction = (b - a) / np.linalg.norm(b - a)
        x = cloth.positions.astype(np.float64)
        along = (x - a) @ direction
        start = x - np.outer((1.0 - slack) * along, direction)  # squeeze the cloth along the pull
        return _built("[task]", tasks.Spread, cloth, start_positions=start, **options)
    return _built("[task]", tasks.Fold, cloth, **options)


def check_task_value(kind: str, key: str, value, cloth, label: str):
    """One task option given outside the file (the command line's ``--vary KEY=...``), checked as [task] checks
    it and named ``label``."""
    rules = TASK_KEYS.get(kind, {})
    if key == "kind" or key not in rules:
        raise ConfigurationError(f"{label}: the {kind} task has no option {key!r}; its options: "
                                 f"{', '.join(sorted(rules))}")
    return check(label, rules[key], value, cloth)


def load_scene_file(path, *, cloth_overrides: dict | None = None, override_labels: dict | None = None) -> SceneFile:
    """Read a TOML scene file (a path, or a built-in scene's name) into a scene or task.

    ``cloth_overrides`` replaces keys of the [cloth] table (the CLI's --spacing and --layers);
    ``override_labels`` names each as its errors should (``{"spacing": "--spacing"}``); an override without a
    label is left out where the cloth's kind has no such key (the dataset's lay-flat plane for a mesh).
    """
    path = Path(path)
    if not path.suffix and (BUILTIN_DIRECTORY / f"{path}.toml").is_file():
        path = BUILTIN_DIRECTORY / f"{path}.toml"
    if not path.is_file():
        raise ConfigurationError(f"scene file {path} does not exist" if not path.is_dir()
                                 else f"scene file {path} is a directory")
    try:
        document = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise ConfigurationError(f"scene file {path} is not valid TOML: {error}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigurationError(f"scene file {path} cannot be read: {error}") from None
    with _InFile(path):
        return _load(document, path, dict(cloth_overrides or {}), dict(override_labels or {}))


def _load(document: dict, path: Path, overrides: dict, labels: dict) -> SceneFile:
    _check_keys("top level", document, _SECTIONS)
    if "cloth" not in document:
        raise ConfigurationError("no [cloth] section: a scene file needs one")
    cloth_table = _check_keys("cloth", document["cloth"], set(document["cloth"]) if isinstance(
        document["cloth"], dict) else ())
    cloth_table = {**cloth_table, **overrides}
    cloth = _cloth(dict(cloth_table), path.parent, {key: labels.get(key) for key in overrides})
    world = _check_keys("world", document.get("world", {}), WORLD_KEYS)
    solver = _solver(document.get("solver", {}))
    run = _checked("[run]", _check_keys("run", document.get("run", {}), RUN_KEYS), RUN_KEYS)
    entries = document.get("colliders", [])
    if not isinstance(entries, list):
        raise ConfigurationError("colliders must be an array of tables ([[colliders]]), got "
                                 f"{toml_value(entries)}")
    obstacles = [_collider(entry, path.parent, number) for number, entry in enumerate(entries, start=1)]
    if "task" in document:
        if world:
            raise ConfigurationError("a [task] lays the cloth on its own table; leave out [world]")
        task_table = _check_keys("task", document["task"], set(document["task"]) if isinstance(
            document["task"], dict) else ())
        task = _task(task_table, cloth)
        for obstacle in obstacles:
            task.scene.add_collider(obstacle)
        return SceneFile(task.scene, task, solver, run, str(path), task_table, list(entries), cloth, cloth_table)
    world = _checked("[world]", world, WORLD_KEYS, cloth)
    pins = world.pop("pins", [])
    scene = _built("[world]", Scene, cloth, colliders=obstacles, **world)
    if pins:
        _built("[world] pins", scene.pin, pins)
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
