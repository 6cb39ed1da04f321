"""How the command line reports trouble: one line in its own words, no traceback unless ``--debug``.

``Parser`` is an ArgumentParser whose usage errors are one line (``warp-cloth run: error: ...``).
``flag_words(message, parser)`` rewrites the Python names a library message may use into the
command's flags (``dt="auto"`` -> ``--dt auto``, ``force=True`` -> ``--force``), from
warp_cloth.options and the command's own arguments. ``check_output(path, flag)`` refuses, before a
run starts, an output path whose folder is missing or unwritable or that is a directory.
``one_line(error, targets)`` is the line printed for any exception: a temporary file beside an output
is named as its target.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import tempfile
from pathlib import Path

from .errors import WarpClothError
from .options import FIELDS

__all__ = ["Parser", "UsageError", "check_output", "flag_words", "one_line"]

# Library keywords that the command line spells differently (the rest follow from the parsers' own dest names
# and warp_cloth.options' flat names).
_ALIASES = {"usd": "--out", "out_dir": "--out", "grasps": "--grasp", "maximize": "--maximize", "executor": "--ray"}
_NEGATIONS = {"--maximize": "--minimize"}


class UsageError(Exception):
    """A command line argparse refuses; ``main`` prints it as one line and exits 2."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, raised as UsageError instead of exiting. A flag's prefix is
    not taken for the flag (``--spacin`` is refused with its closest flag, not run as ``--spacing``)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message):
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def _flags(parser) -> dict:
    """Python name -> (flag, takes no value), from warp_cloth.options and ``parser``'s arguments."""
    names = {f.flat: (f.flag, f.spec.kind is bool) for f in FIELDS.values()}
    for action in getattr(parser, "_actions", []):
        longs = [s for s in action.option_strings if s.startswith("--")] or action.option_strings
        if longs and action.dest not in ("help", "option_flags", "set_options"):
            names.setdefault(action.dest, (longs[0], action.nargs == 0))
    for name, flag in _ALIASES.items():
        names.setdefault(name, (flag, flag in _NEGATIONS))
    return names


_VALUE = r"""(?:"[^"]*"|'[^']*'|[^\s,;)]+)"""


def flag_words(message: str, parser=None) -> str:
    """``message`` with Python argument names written as ``parser``'s flags: ``dt="auto"`` -> ``--dt auto``,
    ``force=True`` -> ``--force``, ``strain_limit=None`` -> ``--strain-limit none``, and a name that
    starts the message or is followed by "must" or a comparison -> its flag. Scene-file messages are
    left as they are (they name the file's keys)."""
    if message.startswith("scene file "):
        return message
    names = _flags(parser)
    pattern = "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True))

    def assignment(match):
        flag, switch = names[match.group(1)]
        value = match.group(2).strip("\"'")
        if value in ("True", "False") and (switch or flag in _NEGATIONS):
            return flag if value == "True" else _NEGATIONS.get(flag, f"{flag} false")
        return f"{flag} {'none' if value == 'None' else value.lower() if value in ('True', 'False') else value}"

    def either(match):  # "maximize=True or False": both ways of saying it
        flag = names[match.group(1)][0]
        return f"{flag} or {_NEGATIONS.get(flag, f'{flag} false')}"

    message = re.sub(rf"(?<![\w.\-\[])({pattern})\s?=\s?True or False\b", either, message)
    message = re.sub(rf"(?<![\w.\-\[])({pattern})\s?=\s?({_VALUE})", assignment, message)
    options = {f.flat for f in FIELDS.values()}

    def bare(match):
        name = match.group(1)
        return names[name][0] if "_" in name or name in options else match.group(0)

    message = re.sub(rf"^({pattern})(?=[\s:])", lambda m: names[m.group(1)][0], message)
    return re.sub(rf"(?<=[\s(])({pattern})(?=\s+(?:must|<=|>=|<|>)\s)", bare, message)


def _writable(folder: Path) -> bool:
    if not os.access(folder, os.W_OK | os.X_OK):
        return False
    try:  # permissions can say yes where the file system says no (read-only mounts, root on /sys)
        handle, probe = tempfile.mkstemp(prefix=".warp-cloth-probe.", dir=folder)
    except OSError:
        return False
    os.close(handle)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return True


def check_output(path, flag: str, *, folder: bool = False, suffixes: tuple = ()) -> Path:
    """``path`` if a run can write it, else a WarpClothError naming ``flag``: its folder must exist and be
    writable and the path must not be a directory (``folder=True``: it must be one, or not exist yet)."""
    target = Path(path)
    shown = f"{flag} {path}"
    if folder:
        if target.exists() and not target.is_dir():
            raise WarpClothError(f"{shown} is a file, not a folder")
        if target.is_dir():
            if not _writable(target):
                raise WarpClothError(f"{shown}: the folder is not writable")
            return target
    elif target.is_dir():
        example = Path(path) / f"out{suffixes[0] if suffixes else ''}"
        raise WarpClothError(f"{shown} is a directory; give a file name, as {example}")
    if suffixes and target.suffix not in suffixes:
        raise WarpClothError(f"{shown} must end in {', '.join(suffixes)}")
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.exists():
        raise WarpClothError(f"{shown}: folder {parent} does not exist")
    if not parent.is_dir():
        raise WarpClothError(f"{shown}: {parent} is not a folder")
    if not _writable(parent):
        raise WarpClothError(f"{shown}: folder {parent} is not writable")
    if target.exists() and not folder and not os.access(target, os.W_OK):
        raise WarpClothError(f"{shown} is read-only")
    return target


# A temporary file written beside a target (warp_cloth._atomic: ".STEM.RANDOM.SUFFIX") -> the target's name.
_TEMPORARY = re.compile(r"(?:(?<=/)|(?<=^)|(?<=[\s'\"]))\.([^/\s'\"]+?)\.[A-Za-z0-9_]{6,}(\.[A-Za-z0-9]+)?"
                        r"(?=$|[\s'\":,])")


def one_line(error: BaseException, targets: dict | None = None, parser=None) -> str:
    """The one line the command line prints for ``error``: its message in flag words, a temporary file named
    as its target; ``targets`` (flag -> output path) names the output an OSError was writing."""
    if isinstance(error, OSError):
        filename = str(error.filename or "")
        plain = _TEMPORARY.sub(lambda m: m.group(1) + (m.group(2) or ""), filename)
        reason = error.strerror or str(error)
        for flag, target in (targets or {}).items():
            target = Path(target)
            if plain and (Path(plain) == target or target in Path(plain).parents):
                return f"cannot write {flag} {target}: {reason}"
        text = f"{reason}: {plain}" if plain else str(error)
    elif isinstance(error, (WarpClothError, ValueError)):
        text = flag_words(str(error), parser)
    else:
        text = f"{type(error).__name__}: {error} (an internal error; --debug shows where)"
    text = _TEMPORARY.sub(lambda m: m.group(1) + (m.group(2) or ""), text)
    return " ".join(text.split()) or type(error).__name__
