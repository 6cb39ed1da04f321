"""The command line's solver options, generated from warp_cloth.options: a flag per field and ``--set``.

``add_option_flags(parser)`` adds ``--self-collision-friction 0.5`` style flags (a boolean flag alone
means true: ``--self-collision``), grouped as the option groups, each with its field's help, range and
one default, plus ``--set GROUP.FIELD=VALUE`` (repeatable). ``solver_options(args, file_solver)`` turns
what was given into a SimOptions, over a scene file's [solver] values, checking every text with the
field's Spec so that an error names the flag as written.
"""

from __future__ import annotations

import argparse

import numpy as np

from ._validate import Spec
from .errors import ConfigurationError, WarpClothError
from .options import FIELDS, GROUPS, SimOptions, assemble, lookup, parse_assignment

# The command line steps with dt = auto unless the scene file or --dt says otherwise (the Python API's default
# is the option's own, 1 ms).
__all__ = ["CLI_DEFAULTS", "DEFAULT_TASK_METRICS", "TASK_METRICS", "USD_SUFFIXES", "WORLD_METRICS",
           "add_option_flags", "check_values", "grasp_candidates", "solver_options"]

CLI_DEFAULTS = {"time.dt": "auto"}


class _OptionFlag(argparse.Action):
    """Records (flag, option key, text) in order; the option's Spec checks the text afterwards."""

    def __init__(self, option_strings, dest, *, key: str, boolean: bool = False, **kwargs):
        self.key = key
        super().__init__(option_strings, dest, nargs="?" if boolean else None, const="true" if boolean else None,
                         **kwargs)

    def __call__(self, parser, namespace, value, option_string=None):
        setattr(namespace, self.dest, [*(getattr(namespace, self.dest, None) or []), (option_string, self.key, value)])


def _metavar(spec) -> str:
    if spec.kind is bool:
        base = "true|false"
    elif spec.kind is str:
        return "{" + ",".join(spec.choices) + "}"
    else:
        base = "INT" if spec.kind is int else "NUMBER"
    return "|".join([base, *spec.words] + (["none"] if spec.nullable else []))


def add_option_flags(parser: argparse.ArgumentParser, exclude: dict | None = None) -> None:
    """One flag per option field (``--self-collision-friction 0.5``) and ``--set GROUP.FIELD=VALUE``, both
    generated from warp_cloth.options with the field's help, range and default.

    ``exclude`` maps fields this command fixes to the reason; they get no flag and ``--set`` refuses them.
    """
    parser.set_defaults(option_exclude=dict(exclude or {}))
    for group, cls in GROUPS.items():
        title = " ".join(cls.__doc__.split("\n\n")[0].split()).rstrip(".")  # the docstring's first paragraph
        section = parser.add_argument_group(f"{title} ({group}.*)")
        for option in (f for f in FIELDS.values() if f.group == group and f.key not in (exclude or {})):
            spec = option.spec
            default = spec.format(CLI_DEFAULTS.get(option.key, option.default))
            value = "" if spec.kind is str else f"{spec.describe()}; "  # choices: the metavar lists them
            text = f"{spec.help} ({value}--set {option.key})"
            flag = section.add_argument(option.flag, action=_OptionFlag, key=option.key, boolean=spec.kind is bool,
                                        dest="option_flags", default=None, metavar=_metavar(spec),
                                        help=text.replace("%", "%%"))
            flag.shown = default  # the help formatter (cli_parser.HelpFormatter) ends the line with it
    parser.add_argument("--set", action="append", dest="set_options", default=None, metavar="GROUP.FIELD=VALUE",
                        help="set an option by its group and field, as self_contact.friction=0.5 or "
                             "strain_limiting.tau=none (repeatable; the value is written as for its flag)")


def solver_options(args, file_solver: dict | None = None) -> SimOptions:
    """The run's options: the scene file's [solver] values, replaced by the flags and ``--set`` (each named as
    written when it is wrong); CLI_DEFAULTS where neither says."""
    file_solver = dict(file_solver or {})
    entries = [(key, FIELDS[key].spec.parse(flag, text), flag)
               for flag, key, text in getattr(args, "option_flags", None) or []]
    entries += [parse_assignment(text) for text in getattr(args, "set_options", None) or []]
    for name, _, label in entries:
        reason = getattr(args, "option_exclude", {}).get(lookup(name).key)
        if reason:
            raise ConfigurationError(f"{label} does not apply here: {reason}")
    given = {lookup(name).key for name, _, _ in entries} | {lookup(name).key for name in file_solver}
    entries += [(key, value, f"the command line's default {key}") for key, value in CLI_DEFAULTS.items()
                if key not in given]
    base = SimOptions.from_values(file_solver, label=lambda key: f"scene file: [solver] {key}")
    return assemble(entries, base)


# The command's own numbers, checked as the options are (one line naming the flag); text until then.
_VALUES = {"duration": Spec(float, unit="s", low=0.0, low_open=True),
           "fps": Spec(float, unit="1/s", low=0.0, low_open=True),
           "spacing": Spec(float, unit="m", low=0.0, low_open=True), "height": Spec(float, unit="m"),
           "batch_size": Spec(int, low=1), "top": Spec(int, low=1), "k": Spec(int, low=1),
           "gradient_steps": Spec(int, low=1), "gradient_step_size": Spec(float, unit="m", low=0.0, low_open=True)}
USD_SUFFIXES = (".usd", ".usda", ".usdc")


def check_values(command, args, argv=()) -> None:
    """Each of the command's own numbers given as text (``--duration``, ``--fps``...) read by its Spec,
    in place; an error names the flag."""
    for item in argv:  # argparse (3.11) reads "--dt=--" as an empty list, or a switch's const: refuse it here
        if item.startswith("-") and item.endswith("=--"):
            command.error(f"{item[:-3]}: '--' is not a value")
    for action in command._actions:
        value = getattr(args, action.dest, None)
        if action.dest in _VALUES and isinstance(value, str):
            setattr(args, action.dest, _VALUES[action.dest].parse(action.option_strings[0], value))


DEFAULT_TASK_METRICS = {"hang": "hang_height", "spread": "coverage", "fold": "fold_error"}


def grasp_candidates(cloth, spec: str) -> list:
    """Grasp points for a search: "all-corners", "edges", "grid", "grid:K" or "name,3,...", as a list."""
    lattice = cloth.lattice
    if spec == "all-corners":
        corners = [name for name in ("bottom_left", "bottom_right", "top_left", "top_right") if name in cloth.points]
        if not corners:
            raise WarpClothError(f"cloth {cloth.name!r} has no named corners; name the grasp points instead")
        return corners
    if spec in ("edges", "grid") or spec.startswith("grid:"):
        if lattice is None:
            raise WarpClothError(f"--grasp {spec} needs a lattice cloth (grid or towel); name the grasp points instead")
        i, j = np.meshgrid(np.arange(lattice.nx), np.arange(lattice.ny))
        index = j * lattice.nx + i
        if spec == "edges":
            on_edge = (i == 0) | (j == 0) | (i == lattice.nx - 1) | (j == lattice.ny - 1)
            return sorted(int(p) for p in index[on_edge])
        step = 1
        if spec.startswith("grid:"):
            try:
                step = int(spec[5:])
            except ValueError:
                raise WarpClothError(f"--grasp grid:K needs an integer K, got {spec!r}") from None
            if step < 1:
                raise WarpClothError(f"--grasp grid:K needs K >= 1, got {step}")
        keep = (i % step == 0) & (j % step == 0)
        return sorted(int(p) for p in index[keep])
    from .scenefile_keys import Point, check

    items = [int(item) if item.strip().lstrip("-").isdigit() else item.strip() for item in spec.split(",")
             if item.strip()]
    if not items:
        raise WarpClothError(f"--grasp {spec!r} names no grasp point")
    return [check("--grasp", Point(), item, cloth) for item in items]


def _value(item: str):
    item = item.strip()
    if item.lstrip("-").isdigit():
        return int(item)
    try:
        return float(item)
    except ValueError:
        return item


def _values(text: str) -> list:
    """Comma-separated values; "a+b" is a tuple (a pair of grasps for spread or fold)."""
    return [tuple(_value(part) for part in item.split("+")) if "+" in item else _value(item)
            for item in text.split(",")]


TASK_METRICS = {"hang": ("hang_height", "hang_width", "cleared_table"), "spread": ("coverage",),
                "fold": ("fold_error",)}
WORLD_METRICS = ("max_strain", "mean_strain", "lowest_z", "highest_z", "max_speed")
"""What ``--metric`` may name: the task's own metrics and the simulator's per-world ones."""
