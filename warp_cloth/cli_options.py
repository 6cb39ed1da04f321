"""The command line's solver options, generated from warp_cloth.options: a flag per field and ``--set``.

``add_option_flags(parser)`` adds ``--self-collision-friction 0.5`` style flags (a boolean flag alone
means true: ``--self-collision``), grouped as the option groups, each with its field's help, range and
one default, plus ``--set GROUP.FIELD=VALUE`` (repeatable). ``solver_options(args, file_solver)`` turns
what was given into a SimOptions, over a scene file's [solver] values, checking every text with the
field's Spec so that an error names the flag as written.
"""

from __future__ import annotations

import argparse

from .errors import ConfigurationError
from .options import FIELDS, GROUPS, SimOptions, assemble, lookup, parse_assignment

# The command line steps with dt = auto unless the scene file or --dt says otherwise (the Python API's default
# is the option's own, 1 ms).
__all__ = ["CLI_DEFAULTS", "HelpFormatter", "add_option_flags", "solver_options"]

CLI_DEFAULTS = {"time.dt": "auto"}


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Adds "(default: X)" only where there is one to show: not for None, nor where the help gives it."""

    def _get_help_string(self, action):
        if action.default is None or "(default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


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
        section = parser.add_argument_group(f"{cls.__doc__.splitlines()[0].rstrip('.')} ({group}.*)")
        for option in (f for f in FIELDS.values() if f.group == group and f.key not in (exclude or {})):
            spec = option.spec
            default = spec.format(CLI_DEFAULTS.get(option.key, option.default))
            value = "" if spec.kind is str else f"{spec.describe()}; "  # choices: the metavar lists them
            text = f"{spec.help} ({value}default {default}; --set {option.key})"
            section.add_argument(option.flag, action=_OptionFlag, key=option.key, boolean=spec.kind is bool,
                                 dest="option_flags", default=None, metavar=_metavar(spec),
                                 help=text.replace("%", "%%"))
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
