"""What each key of a scene file may hold, checked before any constructor sees it.

Every key of every section has a rule: a ``Spec`` (warp_cloth._validate: a number in range, a boolean,
one of some words), ``Vector(n)`` (n numbers), ``Spacing`` (one number or two), ``Point`` (a particle
index or a point name on the cloth), ``Points`` (a list of them) or ``Bases`` (arm base poses).
``check(label, rule, value, cloth)`` returns the value or raises ConfigurationError naming ``label``,
the section and key as the file writes them (``[[colliders]] 2: radius``). The command line checks its
``--vary`` values with the same rules.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields

from ._validate import Spec
from .errors import ConfigurationError
from .materials import Material

__all__ = ["CLOTH_KEYS", "COLLIDER_KEYS", "RUN_KEYS", "TASK_KEYS", "WORLD_KEYS", "Bases", "Point", "Points",
           "Rotation", "Spacing", "Vector", "check", "material_keys", "toml_value"]


def _number(unit: str = "", low=None, *, low_open: bool = False, high=None, nullable: bool = False) -> Spec:
    return Spec(float, unit=unit, low=low, low_open=low_open, high=high, nullable=nullable)


_POSITIVE_M = _number("m", 0.0, low_open=True)
_PLANE = Spec(str, choices=("xy", "xz", "yz"))


@dataclass(frozen=True)
class Vector:
    """``length`` finite numbers (a position, a direction), each in ``unit``."""

    length: int = 3
    unit: str = ""
    positive: bool = False


@dataclass(frozen=True)
class Spacing:
    """One lattice spacing [m] > 0, or two (along i, along j)."""


@dataclass(frozen=True)
class Point:
    """One particle of the cloth: an integer index or a point name."""


@dataclass(frozen=True)
class Points:
    """A list of particles (indices or names); ``length`` fixes how many (0: any)."""

    length: int = 0


@dataclass(frozen=True)
class Rotation:
    """A rotation: a quaternion [x, y, z, w] or a 3x3 matrix (three rows of three numbers)."""


@dataclass(frozen=True)
class Bases:
    """Arm base poses: a list of [x, y, z, yaw] (or 4x4 poses)."""


_GARMENT = {"spacing": _POSITIVE_M, "layers": Spec(int, low=1, high=2), "layer_gap": _POSITIVE_M,
            "plane": _PLANE, "origin": Vector(3, "m")}
CLOTH_KEYS = {
    "grid": {"nx": Spec(int, low=2), "ny": Spec(int, low=2), "spacing": Spacing(), "plane": _PLANE,
             "origin": Vector(3, "m"), "particle_mass": _number("kg", 0.0, low_open=True, nullable=True)},
    "towel": {"width": _POSITIVE_M, "height": _POSITIVE_M, "spacing": _POSITIVE_M, "plane": _PLANE,
              "origin": Vector(3, "m")},
    "shirt": {**_GARMENT, **{k: _POSITIVE_M for k in ("body_width", "body_length", "armhole", "sleeve_length",
                                                      "cuff_width", "sleeve_drop", "neck_width", "neck_depth")}},
    "pants": {**_GARMENT, **{k: _POSITIVE_M for k in ("waist_width", "length", "rise", "leg_width")}},
    "mesh": {"path": Spec(str), "quads": Spec(bool)},
}
"""[cloth] kind -> key -> rule (besides kind, material and name, which every kind takes)."""
WORLD_KEYS = {"gravity": Vector(3, "m/s^2"), "ground": Spec(bool), "ground_height": _number("m"),
              "ground_friction": _number(low=0.0), "wind": Vector(3, "m/s"), "pins": Points()}
_TASK_COMMON = {"table_height": _number("m"), "hold": _number("s", 0.0), "arm_height": _number("m"),
                "bases": Bases(), "table": Spec(str, choices=("plane", "box")), "arm_colliders": Spec(bool)}
_SPEED = _number("m/s", 0.0, low_open=True)
TASK_KEYS = {
    "hang": {"grasp": Point(), "height": _number("m"), "speed": _SPEED, **_TASK_COMMON},
    "spread": {"grasps": Points(2), "span": _number("m", 0.0, low_open=True, nullable=True), "speed": _SPEED,
               "slack": _number("", 0.0, low_open=True, high=1.0), **_TASK_COMMON},
    "fold": {"grasps": Points(), "targets": Points(), "speed": _SPEED, **_TASK_COMMON},
}
"""[task] kind -> key -> rule."""
_COLLIDER_COMMON = {"friction": _number(low=0.0), "static_friction": _number(low=0.0, nullable=True),
                    "name": Spec(str)}
COLLIDER_KEYS = {
    "sphere": {"center": Vector(3, "m"), "radius": _POSITIVE_M, **_COLLIDER_COMMON},
    "box": {"center": Vector(3, "m"), "half_extents": Vector(3, "m", positive=True), "rotation": Rotation(),
            **_COLLIDER_COMMON},
    "capsule": {"p0": Vector(3, "m"), "p1": Vector(3, "m"), "radius": _POSITIVE_M, **_COLLIDER_COMMON},
    "mesh": {"path": Spec(str), **_COLLIDER_COMMON},
}
"""[[colliders]] kind -> key -> rule."""
COLLIDER_REQUIRED = {"sphere": ("center", "radius"), "box": ("center", "half_extents"),
                     "capsule": ("p0", "p1", "radius"), "mesh": ("path",)}
RUN_KEYS = {"duration": _number("s", 0.0, low_open=True), "fps": _number("1/s", 0.0, low_open=True)}


def material_keys() -> tuple:
    """(rules, required): a Spec per Material field (density and thickness > 0, the rest >= 0) and the fields
    without a default."""
    rules = {f.name: _number(low=0.0, low_open=f.name in ("density", "thickness")) for f in fields(Material)}
    return rules, tuple(f.name for f in fields(Material) if f.default is MISSING)


def toml_value(value) -> str:
    """``value`` as TOML writes it ("big", true, [1, 2])."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    return str(value)


def _fail(label: str, what: str, value) -> ConfigurationError:
    return ConfigurationError(f"{label} must be {what}, got {toml_value(value)}")


def _scalar(label: str, spec: Spec, value):
    if isinstance(value, (list, dict)):
        raise _fail(label, spec.describe(), value)
    try:
        return spec.check(label, value)
    except ConfigurationError:  # a wrong type: say it with the value as the file writes it
        wrong_type = isinstance(value, (str, bool)) if spec.kind is not str else not isinstance(value, str)
        if wrong_type:
            raise _fail(label, spec.describe(), value) from None
        raise


def _point(label: str, value, cloth):
    if isinstance(value, str):
        if cloth is not None and value not in cloth.points:
            known = ", ".join(sorted(cloth.points)) or "none: give particle indices"
            raise ConfigurationError(f"{label}: no point named {value!r} on cloth {cloth.name!r} "
                                     f"(its points: {known})")
        return value
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(label, "a particle index (an integer) or a point name", value)
    if cloth is not None and not 0 <= value < cloth.particle_count:
        raise ConfigurationError(f"{label} {value} is out of range: the cloth has {cloth.particle_count} "
                                 f"particles (0..{cloth.particle_count - 1})")
    return value


def check(label: str, rule, value, cloth=None):
    """``value`` checked against ``rule``; a ConfigurationError names ``label`` and shows the value as TOML."""
    if rule is None:
        return value
    if isinstance(rule, Spec):
        return _scalar(label, rule, value)
    if isinstance(rule, Vector):
        unit = f" [{rule.unit}]" if rule.unit else ""
        what = f"{rule.length} numbers{' > 0' if rule.positive else ''}{unit}, as [{', '.join(['0.0'] * rule.length)}]"
        if not isinstance(value, list) or len(value) != rule.length:
            raise _fail(label, what, value)
        element = _number(rule.unit, 0.0 if rule.positive else None, low_open=rule.positive)
        return [_scalar(f"{label}[{k}]", element, v) for k, v in enumerate(value)]
    if isinstance(rule, Spacing):
        if isinstance(value, list):
            if len(value) != 2:
                raise _fail(label, "a number > 0 [m] or two (along i, along j)", value)
            return [_scalar(f"{label}[{k}]", _POSITIVE_M, v) for k, v in enumerate(value)]
        return _scalar(label, _POSITIVE_M, value)
    if isinstance(rule, Point):
        return _point(label, value, cloth)
    if isinstance(rule, Points):
        many = f"{rule.length} " if rule.length else ""
        if not isinstance(value, (list, tuple)) or (rule.length and len(value) != rule.length):
            raise _fail(label, f"a list of {many}particle indices or point names, as [\"top_left\", 3]", value)
        return [_point(f"{label}[{k}]", v, cloth) for k, v in enumerate(value)]
    if isinstance(rule, Rotation):
        if isinstance(value, list) and len(value) == 3 and all(isinstance(row, list) for row in value):
            return [check(f"{label}[{r}]", Vector(3), row) for r, row in enumerate(value)]
        if isinstance(value, list) and len(value) == 4:
            return check(label, Vector(4), value)
        raise _fail(label, "a quaternion [x, y, z, w] or a 3x3 matrix [[...], [...], [...]]", value)
    if isinstance(rule, Bases):
        if not isinstance(value, list) or not value:
            raise _fail(label, "a list of arm base poses, [[x, y, z, yaw], ...]", value)
        out = []
        for k, base in enumerate(value):
            if isinstance(base, list) and len(base) == 4 and all(isinstance(row, list) for row in base):
                out.append([check(f"{label}[{k}][{r}]", Vector(4), row) for r, row in enumerate(base)])
            elif isinstance(base, list) and len(base) == 4:
                out.append(check(f"{label}[{k}]", Vector(4), base))
            else:
                raise ConfigurationError(f"{label}[{k}]: an arm base must be [x, y, z, yaw] [m, m, m, rad] or a "
                                         f"4x4 pose, got {toml_value(base)}")
        return out
    raise TypeError(f"no such rule {rule!r}")  # pragma: no cover - a programming error
