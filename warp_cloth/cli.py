"""The ``warp-cloth`` command line: ``main`` parses (warp_cloth.cli_parser), runs a handler
(warp_cloth.cli_commands) and turns any error into one line (warp_cloth.cli_errors).

Extending it: a module of its own with any of

    register(commands)       add subcommands to the subparsers action; each parser sets
                             ``set_defaults(handler=function)``, called as ``function(args)``
    add_flags(parsers)       add flags to existing parsers: ``parsers`` maps "" (the top level, global
                             flags), "run", "search", "dataset", "lookup", "scenes" to their parsers
    before_command(args)     called before any command's handler (logging, verbosity); setting
                             ``args.keep_frames = True`` there makes ``run`` keep every frame
    after_run(args, result)  called by ``run`` after a successful run with its RunResult

and its name in ``EXTENSIONS`` (one line); nothing else here changes.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ._validate import did_you_mean
from .cli_errors import UsageError, flag_words, one_line
from .cli_options import _values, check_values, grasp_candidates, solver_options

__all__ = ["EXTENSIONS", "main"]

EXTENSIONS: list[str] = ["warp_cloth.envs.cli", "warp_cloth.cli_preview", "warp_cloth.cli_workers"]
"""Modules (dotted names, imported when the command line starts) that extend the command line."""

# Kept importable from here (older tests and scripts use them).
_REEXPORTED = (_values, grasp_candidates, solver_options)


def _extensions() -> list:
    return [importlib.import_module(name) for name in EXTENSIONS]


def _parser(extensions=None) -> argparse.ArgumentParser:
    """The ``warp-cloth`` argument parser; ``parser.command_parsers`` maps each command ("" the top level) to it."""
    from .cli_parser import build

    return build(_extensions() if extensions is None else extensions)


def _warning(message, category, filename, lineno, file=None, line=None, *, parser=None):
    """Warnings as one line each (``warp-cloth: warning: ...``) in the command's flag words, not Python's two."""
    print(f"warp-cloth: warning: {' '.join(flag_words(str(message), parser).split())}", file=sys.stderr)


def main(argv=None) -> int:
    """Run the command line on ``argv`` (default sys.argv); returns the exit status: 0, 1 for an error or a
    run whose every job failed, 2 for a command line argparse refuses, 130 when interrupted."""
    import functools
    import traceback
    import warnings

    extensions = _extensions()
    parser = _parser(extensions)
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    if not [a for a in argv if a not in ("--debug", "--verbose")]:
        argv = [*argv, "run"]
    command, targets = parser, {}
    try:
        args, unknown = parser.parse_known_args(argv)
        command = parser.command_parsers.get(args.command or "", parser)
        if unknown:
            flags = [flag for action in command._actions for flag in action.option_strings]
            hint = did_you_mean(unknown[0].partition("=")[0], flags)
            command.error(f"unrecognized arguments: {' '.join(unknown)}{hint}")
        if args.command is None:
            parser.print_help()
            return 2
        check_values(command, args, argv)
        targets = {flag: getattr(args, dest) for flag, dest in
                   (("--out", "out"), ("--json", "json_path"), ("--depth-out", "depth_out"),
                    ("--silhouette-out", "silhouette_out"), ("--preview", "preview")) if getattr(args, dest, None)}
        args.command_parser = command  # handlers write library messages in its flag words
        with warnings.catch_warnings():
            warnings.showwarning = functools.partial(_warning, parser=command)
            return _command(args, extensions)
    except UsageError as error:
        print(error, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("warp-cloth: interrupted", file=sys.stderr)
        return 130
    except Exception as error:  # one line for anything; the traceback only with --debug
        if debug:
            traceback.print_exc()
        print(f"warp-cloth: error: {one_line(error, targets, command)}", file=sys.stderr)
        return 1


def _command(args, extensions) -> int:
    from ._output import cli_start
    from .cli_commands import HANDLERS

    cli_start(args)  # --verbose, --device checked, the compile notice
    for extension in extensions:
        if hasattr(extension, "before_command"):
            extension.before_command(args)
    handler = HANDLERS.get(args.handler, args.handler) if isinstance(args.handler, str) else args.handler
    result = handler(args)
    if args.command == "run":
        for extension in extensions:
            if hasattr(extension, "after_run"):
                extension.after_run(args, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
