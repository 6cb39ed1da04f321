"""The Simulator's options, defined once: one frozen dataclass per group, each field typed and documented.

    time             integrator, dt, dt_safety, force, cuda_graph, fused
    springs          kernel, serial, fast_math
    strain_limiting  tau, iterations
    self_contact     enabled, thickness, friction, triangles, triangle_search, iterations
    implicit         cg_tolerance, cg_max_iterations
    xpbd             iterations
    divergence       max_speed, max_distance, policy
    health           on_violation, max_oscillation, strain_tolerance, energy_tolerance, penetration_tolerance

Every field carries a ``Spec`` (warp_cloth._validate): its type, unit, range or choices and one line
of help, and a flat name, the Simulator keyword (``strain_limiting.tau`` is ``strain_limit``). The
Simulator's keywords, a scene file's ``[solver]`` table and the command line's flags and
``--set GROUP.FIELD=VALUE`` overrides are all derived from these classes, and checked by the same
``Spec.check``. A group checks its fields when it is built, so an option object is always valid.

A new option is one ``option(...)`` field in its group (a new group: one dataclass here and one
SimOptions field); the keyword, the scene-file key, the flag, ``--set`` and the checks follow, and
tests/test_options.py asks for a probe saying where the library reads it.

    opts = wc.SimOptions(self_contact=wc.options.SelfContactOptions(enabled=True, friction=0.5))
    opts = wc.SimOptions.from_values({"integrator": "xpbd", "xpbd.iterations": 16})
    sim = wc.Simulator(scene, options=opts, dt="auto")   # keywords win over the object's fields
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar

from ._validate import Spec, did_you_mean
from .collision import TRIANGLE_SEARCHES
from .errors import ConfigurationError
from .solver import INTEGRATORS, SPRING_KERNELS

__all__ = [
    "FIELDS",
    "GROUPS",
    "DivergenceOptions",
    "HealthOptions",
    "ImplicitOptions",
    "OptionField",
    "SelfContactOptions",
    "SpringOptions",
    "StrainLimitOptions",
    "TimeOptions",
    "XPBDOptions",
    "option",
]



def option(default, kind: type, help: str, *, flat: str, unit: str = "", low=None, high=None,
           low_open: bool = False, high_open: bool = False, choices=(), words=(), nullable: bool = False):
    """A dataclass field whose metadata holds its ``Spec`` and its flat (Simulator keyword) name."""
    spec = Spec(kind, help, unit, low, high, low_open, high_open, tuple(choices), tuple(words), nullable)
    return field(default=default, metadata={"spec": spec, "flat": flat})


class _Group:
    """Checks (and normalises) every field when a group is built, naming it ``group.field``."""

    group: ClassVar[str] = ""

    def __post_init__(self):
        for f in fields(self):
            value = f.metadata["spec"].check(f"{self.group}.{f.name}", getattr(self, f.name))
            object.__setattr__(self, f.name, value)


@dataclass(frozen=True)
class TimeOptions(_Group):
    """Time stepping."""

    group: ClassVar[str] = "time"
    integrator: str = option(
        "symplectic_euler", str, "time integration scheme (forward_euler is explicit_euler)",
        flat="integrator", choices=INTEGRATORS)
    dt: float | str = option(
        1.0e-3, float, "substep, or auto: dt_safety times the integrator's stable-step estimate and, with contact, "
        "at most half the thickness per 1 m/s", flat="dt", unit="s", low=0.0, low_open=True, words=("auto",))
    dt_safety: float = option(
        0.5, float, "the fraction of the stable-step estimate that dt auto takes", flat="dt_safety",
        low=0.0, low_open=True, high=1.0)
    force: bool = option(
        False, bool, "run even when dt is more than twice an explicit integrator's stable-step estimate",
        flat="force")
    cuda_graph: bool = option(
        True, bool, "on CUDA, capture each frame's substeps as a CUDA graph and replay it", flat="cuda_graph")
    fused: bool | None = option(
        None, bool, "on the CPU, run a frame's Euler substeps (springs, strain limit, listed self-contact) in one "
        "single-thread launch, bitwise the same results; none: where faster (up to 4096 particles)",
        flat="fused_steps", nullable=True)


@dataclass(frozen=True)
class SpringOptions(_Group):
    """The spring pass."""

    group: ClassVar[str] = "springs"
    kernel: str = option(
        "auto", str, "spring topology: lattice (index arithmetic, Cloth.grid only), csr (any), auto, or "
        "lattice_tiles (the lattice's Euler pass from shared-memory tiles, for one large cloth on a GPU)",
        flat="spring_kernel", choices=SPRING_KERNELS)
    serial: bool | None = option(
        None, bool, "one thread visiting particles in order (the spring pass and XPBD's sweeps) or one thread "
        "per particle; none: serial on the CPU, parallel on CUDA", flat="serial", nullable=True)
    fast_math: bool = option(
        False, bool, "compile the Euler spring pass with CUDA fast math (faster, differs at float rounding)",
        flat="fast_math")


@dataclass(frozen=True)
class StrainLimitOptions(_Group):
    """Strain limiting (Provot 1995)."""

    group: ClassVar[str] = "strain_limiting"
    tau: float | None = option(
        0.1, float, "Provot's tau: springs longer than (1 + tau) rest length are shortened; none turns it off",
        flat="strain_limit", low=0.0, low_open=True, nullable=True)
    iterations: int = option(
        8, int, "Gauss-Seidel strain-limiting sweeps per substep", flat="strain_limit_iterations", low=1)


@dataclass(frozen=True)
class SelfContactOptions(_Group):
    """Self-contact: the cloth kept from passing through itself."""

    group: ClassVar[str] = "self_contact"
    enabled: bool = option(
        False, bool, "keep the cloth from passing through itself (hash grid of particles, and triangles)",
        flat="self_collision")
    thickness: float | None = option(
        None, float, "distance kept between layers; none: the material's thickness", flat="collision_thickness",
        unit="m", low=0.0, low_open=True, nullable=True)
    friction: float = option(
        0.3, float, "Coulomb friction coefficient between layers", flat="self_collision_friction", low=0.0)
    triangles: bool | str = option(
        "auto", bool, "also test particles against the cloth's triangles; auto: when a face edge is longer "
        "than the thickness", flat="self_collision_triangles", words=("auto",))
    triangle_search: str = option(
        "auto", str, "how particles find nearby triangles: grid (the particle hash grid), bvh, or auto (by "
        "device and size)", flat="self_collision_triangle_search", choices=TRIANGLE_SEARCHES)
    iterations: int = option(
        1, int, "self-collision passes per substep", flat="self_collision_iterations", low=1)


@dataclass(frozen=True)
class ImplicitOptions(_Group):
    """Implicit Euler's conjugate-gradient solve."""

    group: ClassVar[str] = "implicit"
    cg_tolerance: float = option(
        1.0e-5, float, "relative residual at which implicit Euler's conjugate gradients stop",
        flat="cg_tolerance", low=0.0, low_open=True, high=1.0, high_open=True)
    cg_max_iterations: int = option(
        100, int, "the most conjugate-gradient iterations per implicit Euler step", flat="cg_max_iterations", low=1)


@dataclass(frozen=True)
class XPBDOptions(_Group):
    """XPBD's constraint solve."""

    group: ClassVar[str] = "xpbd"
    iterations: int = option(
        8, int, "XPBD constraint sweeps per step (few sweeps leave the cloth softer than its springs)",
        flat="xpbd_iterations", low=1)


@dataclass(frozen=True)
class DivergenceOptions(_Group):
    """What counts as a runaway state, and what happens then."""

    group: ClassVar[str] = "divergence"
    max_speed: float = option(
        500.0, float, "a particle faster than this counts as a runaway state", flat="max_speed",
        unit="m/s", low=0.0, low_open=True)
    max_distance: float = option(
        1.0e4, float, "a particle farther than this from the origin counts as a runaway state",
        flat="max_distance", unit="m", low=0.0, low_open=True)
    policy: str = option(
        "raise", str, "on divergence: raise SimulationDiverged, or freeze the world that went bad and go on",
        flat="on_divergence", choices=("raise", "freeze"))


@dataclass(frozen=True)
class HealthOptions(_Group):
    """The contracts every run is checked against, per world and frame (warp_cloth.health), and what a
    violation does."""

    group: ClassVar[str] = "health"
    on_violation: str = option(
        "warn", str, "on a broken contract: warn (HealthWarning), raise HealthViolation, or freeze that world and "
        "go on", flat="on_violation", choices=("warn", "raise", "freeze"))
    max_oscillation: float = option(
        10.0, float, "a free particle faster than its frame's travel explains by more than this is jittering",
        flat="health_max_oscillation", unit="m/s", low=0.0, low_open=True)
    strain_tolerance: float = option(
        1.0, float, "with strain limiting, a strain above (1 + this) x tau means the limiter failed (8 sweeps "
        "leave ~1.7 tau on a 32 x 32 hang)",
        flat="health_strain_tolerance", low=0.0)
    energy_tolerance: float = option(
        0.5, float, "energy gain allowed beyond what gravity, wind and the drivers add, in units of the world's "
        "mass x g x cloth diagonal", flat="health_energy_tolerance", low=0.0)
    penetration_tolerance: float = option(
        0.5, float, "the deepest allowed penetration into a collider or into the cloth, in cloth (or collision) "
        "thicknesses", flat="health_penetration_tolerance", low=0.0)


@dataclass(frozen=True)
class SimOptions:
    """Every option of a Simulator, one frozen group each (see the module docstring)."""

    time: TimeOptions = field(default_factory=TimeOptions)
    springs: SpringOptions = field(default_factory=SpringOptions)
    strain_limiting: StrainLimitOptions = field(default_factory=StrainLimitOptions)
    self_contact: SelfContactOptions = field(default_factory=SelfContactOptions)
    implicit: ImplicitOptions = field(default_factory=ImplicitOptions)
    xpbd: XPBDOptions = field(default_factory=XPBDOptions)
    divergence: DivergenceOptions = field(default_factory=DivergenceOptions)
    health: HealthOptions = field(default_factory=HealthOptions)

    def __post_init__(self):
        for f in fields(self):
            group = GROUPS[f.name]
            if not isinstance(getattr(self, f.name), group):
                raise ConfigurationError(f"SimOptions.{f.name} must be of type {group.__name__}, "
                                         f"got {type(getattr(self, f.name)).__name__}")

    @classmethod
    def from_values(cls, values: Mapping[str, Any], *, base: SimOptions | None = None, label=None) -> SimOptions:
        """``base`` (default: the defaults) with ``values`` set; keys are flat names or ``group.field``
        (or a group name holding a dict of its fields, as TOML's tables arrive).

        ``label(key)`` is how an error names a key (default the key itself).
        """
        label = label or str
        return assemble([(key, value, label(key)) for key, value in flatten(values)], base)

    def override(self, *assignments: str, label: str = "--set") -> SimOptions:
        """These options with text assignments applied: ``"self_contact.friction=0.5"`` (as ``--set``)."""
        return assemble([parse_assignment(text, label) for text in assignments], self)

    def flat(self) -> dict:
        """Flat name -> value for every field (``Simulator(scene, **opts.flat())`` builds the same)."""
        return {f.flat: getattr(getattr(self, f.group), f.name) for f in FIELDS.values()}


GROUPS: dict = {f.name: f.default_factory for f in fields(SimOptions)}
"""Group name -> its dataclass, in SimOptions' order."""


@dataclass(frozen=True)
class OptionField:
    """One option: its group, field name, flat name, Spec and default."""

    group: str
    name: str
    flat: str
    spec: Spec
    default: Any

    @property
    def key(self) -> str:
        """The dotted name, ``group.field``."""
        return f"{self.group}.{self.name}"

    @property
    def flag(self) -> str:
        """The command-line flag, ``--flat-name``."""
        return "--" + self.flat.replace("_", "-")


FIELDS: dict = {
    f"{group}.{f.name}": OptionField(group, f.name, f.metadata["flat"], f.metadata["spec"], f.default)
    for group, cls in GROUPS.items() for f in fields(cls)
}
"""``group.field`` -> OptionField, for every field of every group."""
_BY_NAME = {**FIELDS, **{f.flat: f for f in FIELDS.values()}}
assert len(_BY_NAME) == 2 * len(FIELDS), "flat names must be unique and differ from the dotted ones"


def lookup(name: str, where: str = "") -> OptionField:
    """The field a flat or dotted name stands for; an unknown name is refused with the closest known one."""
    found = _BY_NAME.get(name) if isinstance(name, str) else None
    if found is not None:
        return found
    name = str(name)
    if name in GROUPS:
        example = next(key for key in FIELDS if key.startswith(f"{name}."))
        raise ConfigurationError(f"{name!r}{where} is an option group: set its fields, as {example}")
    known = list(FIELDS) if "." in name else [f.flat for f in FIELDS.values()]
    same_field = [key for key, f in FIELDS.items() if f.name == name.rpartition(".")[2]]
    if same_field and name not in same_field:
        hint = f"; did you mean {' or '.join(repr(key) for key in same_field)}?"
    else:
        hint = did_you_mean(name, known) or did_you_mean(name, _BY_NAME) or f"; the options are {', '.join(known)}"
    raise ConfigurationError(f"unknown option {name!r}{where}{hint}")


def flatten(values: Mapping[str, Any]) -> list:
    """(key, value) pairs of ``values``, a group's nested dict ({"xpbd": {"iterations": 4}}) as ``xpbd.iterations``."""
    pairs = []
    for key, value in values.items():
        if key in GROUPS and isinstance(value, Mapping):
            pairs += [(f"{key}.{name}", inner) for name, inner in value.items()]
        else:
            pairs.append((key, value))
    return pairs


def parse_assignment(text: str, label: str = "--set") -> tuple:
    """``"group.field=value"`` -> (key, value parsed by the field's Spec, ``label key`` for errors)."""
    key, sep, raw = str(text).partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigurationError(f"{label} takes GROUP.FIELD=VALUE (as self_contact.friction=0.5), got {text!r}")
    found = lookup(key, f" in {label} {text}")
    return key, found.spec.parse(f"{label} {key}", raw), f"{label} {key}"


def assemble(entries: Iterable[tuple], base: SimOptions | None = None) -> SimOptions:
    """``base`` with (name, value, label) entries set, each checked by its field's Spec and named by its label.

    A field set twice (``dt`` and ``time.dt``, or a flag and ``--set``) is refused.
    """
    chosen: dict = {}
    for name, value, label in entries:
        found = lookup(name, "" if label == name else f" ({label})")
        if found.key in chosen:
            raise ConfigurationError(f"{chosen[found.key][1]} and {label} both set {found.key}: give it once")
        chosen[found.key] = (found.spec.check(label, value), label)
    base = SimOptions() if base is None else base
    groups = {}
    for group in GROUPS:
        updates = {FIELDS[key].name: value for key, (value, _) in chosen.items() if FIELDS[key].group == group}
        groups[group] = replace(getattr(base, group), **updates) if updates else getattr(base, group)
    return SimOptions(**groups)


def resolve(options=None, keywords: Mapping[str, Any] | None = None) -> SimOptions:
    """The Simulator's options: ``options`` (a SimOptions, one group, a list of groups, or a dict of flat or
    dotted names), then ``keywords`` (flat names, as the Simulator takes them) on top."""
    if options is None or isinstance(options, SimOptions):
        base = options
    elif isinstance(options, _Group):
        base = replace(SimOptions(), **{options.group: options})
    elif isinstance(options, Mapping):
        base = SimOptions.from_values(options, label=lambda key: f"options[{key!r}]")
    elif isinstance(options, (list, tuple)) and all(isinstance(g, _Group) for g in options):
        groups = [g.group for g in options]
        twice = sorted({g for g in groups if groups.count(g) > 1})
        if twice:
            raise ConfigurationError(f"options lists the {', '.join(twice)} group more than once")
        base = replace(SimOptions(), **{g.group: g for g in options})
    else:
        raise ConfigurationError(
            f"options must be a SimOptions, an option group ({', '.join(c.__name__ for c in GROUPS.values())}), "
            f"a list of groups or a dict of option names, got {type(options).__name__}")
    return SimOptions.from_values(keywords or {}, base=base)


def with_option_keywords(function):
    """Give ``function`` (which takes ``**keywords``) a signature listing every flat option with its default."""
    signature = inspect.signature(function)
    head = [p for p in signature.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    extra = [inspect.Parameter(f.flat, inspect.Parameter.KEYWORD_ONLY, default=f.default) for f in FIELDS.values()]
    function.__signature__ = signature.replace(parameters=[*head, *extra])
    return function
