"""The ``warp-cloth`` argument parsers: one ``add_*`` function per subcommand, and the help format they share.

Every flag has a help line and at most one default in it: ``add(parser, *flags, help=..., shown=...)``
adds an argument whose help the formatter ends with ``(default: X)``, X being ``shown`` (a
description, as "the scene's") or else the argument's own default when it has one worth printing.
Help texts themselves never say "default" (tests/test_cli_help.py walks every parser for that).

``build(extensions)`` makes the whole parser: the built-in subcommands, then each extension module's
``register(commands)`` (new subcommands) and ``add_flags(parsers)`` (flags on existing ones). The
handler of every subcommand is its parser's ``handler`` default (``args.handler(args)``).
"""

from __future__ import annotations

import argparse
import sys

from ._output import add_cli_flags
from .cli_errors import Parser
from .cli_options import add_option_flags
from .options import FIELDS

__all__ = ["DEVICE_HELP", "RAY_HELP", "HelpFormatter", "add", "build"]

DEVICE_HELP = "Warp device: cpu, cuda or cuda:N"
DEVICE_SHOWN = "CUDA when present, else the CPU"
RAY_HELP = ("run the batches on a Ray cluster: 'local' starts one on this machine, 'auto' joins the one "
            "RAY_ADDRESS or 'ray start' made, ray://HOST:10001 joins one through Ray Client")


class HelpFormatter(argparse.HelpFormatter):
    """Ends each help line with one ``(default: X)``: the argument's ``shown`` text, else its default when
    that says something (not None, False, an empty list or a suppressed value). Descriptions are wrapped
    by paragraph; a line indented by two spaces (a command to type) is kept as written."""

    def _fill_text(self, text, width, indent):
        import textwrap

        paragraphs = []
        for paragraph in text.split("\n\n"):
            lines = paragraph.splitlines()
            prose = [line for line in lines if not line.startswith("  ")]
            commands = [indent + line for line in lines if line.startswith("  ")]
            filled = textwrap.fill(" ".join(prose), width, initial_indent=indent, subsequent_indent=indent)
            paragraphs.append("\n".join(([filled] if prose else []) + commands))
        return "\n\n".join(paragraphs)

    def _get_help_string(self, action):
        text = action.help or ""
        shown = getattr(action, "shown", None)
        worth_showing = action.default not in (None, False, [], argparse.SUPPRESS)
        if shown is None and worth_showing and (action.option_strings or action.nargs == "?"):
            shown = action.default
        return f"{text} (default: {str(shown).replace('%', '%%')})" if shown is not None else text


def add(parser, *flags, shown=None, **kwargs) -> argparse.Action:
    """``parser.add_argument(*flags, **kwargs)``, with ``shown`` as the default the help prints."""
    action = parser.add_argument(*flags, **kwargs)
    action.shown = shown
    return action


def _command(commands, name: str, help: str, description: str, handler: str) -> argparse.ArgumentParser:
    parser = commands.add_parser(name, help=help, description=description, formatter_class=HelpFormatter)
    parser.set_defaults(handler=handler)
    return parser


def add_scenes(commands):
    scenes = _command(commands, "scenes", "list the built-in scenes", "List the built-in scenes, or print one's "
                      "scene file.", "scenes")
    add(scenes, "--show", metavar="NAME", help="print a built-in scene file (a starting point for your own TOML scene)")
    return scenes


def add_run(commands):
    run = _command(commands, "run", "run a built-in scene or a scene file and write USD",
                   "Run a built-in scene or a TOML scene file, show a progress bar, print a summary and write a "
                   "USD file named after the scene (hang.usd, pinned.usd, my_scene.usd).", "run")
    add(run, "scene", nargs="?", default="hang",
        help="a built-in scene (see 'warp-cloth scenes'; 'hang' is the paper's experiment, lifted by a UR5) or a "
             "TOML scene file; options given here override the file's")
    add(run, "--garment", choices=("towel", "shirt", "pants"), help="hang this garment (the same as naming its scene)")
    add(run, "--spacing", metavar="METRES", shown="the scene's", help="the cloth's lattice spacing [m]")
    add(run, "--layers", type=int, choices=(1, 2), shown="the scene's",
        help="a shirt's or pants' layers (2: front and back sewn)")
    add(run, "--out", metavar="FILE", shown="SCENE.usd, named after the scene",
        help="USD file to write (.usd, .usda or .usdc)")
    add(run, "--duration", metavar="SECONDS", shown="the scene's; a task runs to its end", help="simulated time [s]")
    add(run, "--fps", metavar="RATE", shown="the scene's, else 30", help="frames per second written to USD [1/s]")
    add(run, "--device", shown=DEVICE_SHOWN, help=DEVICE_HELP)
    add(run, "--json", dest="json_path", metavar="PATH", help="also write the metrics as JSON")
    add(run, "--no-progress", action="store_true", help="hide the progress bar")
    observation = run.add_argument_group(
        "observation images of the last frame (what 'warp-cloth lookup' reads)",
        "The cloth of world 0, seen without noise by the camera 'warp-cloth dataset' uses for it "
        "(or by a database's own: --camera DIR).")
    add(observation, "--depth-out", metavar="PNG", help="write the depth image (16-bit PNG, millimetres)")
    add(observation, "--silhouette-out", metavar="PNG", help="write the silhouette (8-bit PNG)")
    add(observation, "--camera", metavar="DIR", shown="the camera 'dataset' makes for this cloth and lift height",
        help="use the camera of this 'dataset' database (its index.json)")
    add_option_flags(run)
    return run


def add_search(commands):
    search = _command(commands, "search", "rank candidate grasps (or other task options) of a task scene",
                      "Simulate candidate grasps of a task scene together, as worlds of one batch, print the ranking "
                      "and write the best candidate's run to USD.", "search")
    add(search, "scene", nargs="?", default="hang", help="a built-in task scene or a TOML file with a [task]")
    add(search, "--grasp", metavar="POINTS", shown="all-corners, for the hang task",
        help="hang's grasp candidates: all-corners, edges, grid (every particle), grid:K (every K-th along each "
             "side), or names/indices separated by commas")
    add(search, "--vary", action="append", default=[], metavar="KEY=V1,V2",
        help="another task option to vary (numbers or names; A+B is a pair, as in "
             "grasps=bottom_left+bottom_right,top_left+top_right); several multiply out")
    add(search, "--metric", shown="the task's own: hang_height, coverage or fold_error",
        help="the task metric to rank by (a task metric or max_strain, mean_strain, lowest_z, highest_z, max_speed)")
    direction = search.add_mutually_exclusive_group()
    add(direction, "--maximize", dest="maximize", action="store_const", const=True,
        shown="known for the tasks' own metrics", help="larger metric is better")
    add(direction, "--minimize", dest="maximize", action="store_const", const=False, help="smaller metric is better")
    add(search, "--batch-size", default=1024, metavar="WORLDS", help="worlds per batched run")
    add(search, "--top", default=20, metavar="ROWS", help="rows of the ranking to print")
    add(search, "--out", metavar="FILE", shown="SCENE_best.usd", help="USD file for the best candidate's replay")
    add(search, "--duration", metavar="SECONDS", shown="the task's", help="simulated time [s]")
    add(search, "--device", shown=DEVICE_SHOWN, help=DEVICE_HELP)
    add(search, "--json", dest="json_path", metavar="PATH", help="also write the ranking as JSON")
    add(search, "--no-progress", action="store_true", help="hide the progress bar")
    add(search, "--ray", metavar="ADDRESS", shown="in this process", help=RAY_HELP)
    refine = search.add_argument_group(
        "refining the best candidate by gradient",
        "With --method gradient the best candidate's gripper paths are refined by gradient through the simulation "
        "against a smooth surrogate of coverage or fold_error; the refined run is what --out writes.")
    add(refine, "--method", choices=("batched", "gradient"), default="batched",
        help="batched: the ranking alone; gradient: then refine the best candidate's gripper waypoints")
    add(refine, "--gradient-steps", metavar="STEPS", shown="5", help="gradient steps of the refinement")
    add(refine, "--gradient-step-size", metavar="METRES", shown="0.01",
        help="the largest waypoint move of a step [m], halved when a step does not improve the score")
    add_option_flags(search, exclude={"divergence.policy": "a search freezes a candidate that diverges and "
                                                           "ranks the rest (it fails alone)"})
    return search


def add_dataset(commands):
    dataset = _command(commands, "dataset", "write a database of simulated states (grasps x materials) with depth "
                       "images", "Hang a garment by every chosen grasp point with every chosen material (batched), "
                       "and write each final state, depth image and silhouette as .npz files plus index.json.",
                       "dataset")
    add(dataset, "garment", nargs="?", default="towel",
        help="a built-in scene (towel, shirt, pants, ...) or a TOML file; its [cloth] is laid flat, and a hang "
             "[task] gives its options (arm_height, speed, hold, ...) but the grasp")
    add(dataset, "--grasp", default="all-corners", metavar="POINTS",
        help="as for 'search': all-corners, edges, grid, grid:K, or names/indices separated by commas")
    add(dataset, "--materials", default="seed_table_i", metavar="NAMES", help="material presets, separated by commas")
    add(dataset, "--height", metavar="METRES", shown="the scene's hang task's, else 0.6", help="lift height [m]")
    add(dataset, "--duration", metavar="SECONDS", shown="the lift plus the task's hold", help="simulated time [s]")
    add(dataset, "--out", default="dataset", metavar="DIR", help="directory to write (a stopped run resumes there)")
    add(dataset, "--batch-size", default=256, metavar="WORLDS", help="worlds per batched run")
    add(dataset, "--dt", metavar="NUMBER|auto", shown="the scene file's [solver] dt, else auto",
        help=f"substep: {FIELDS['time.dt'].spec.describe()}")
    add(dataset, "--device", shown=DEVICE_SHOWN, help=DEVICE_HELP)
    add(dataset, "--no-progress", action="store_true", help="hide the progress bar")
    add(dataset, "--ray", metavar="ADDRESS", shown="in this process", help=RAY_HELP)
    return dataset


def add_lookup(commands):
    lookup = _command(commands, "lookup", "find the database states nearest to a depth or silhouette PNG",
                      "Nearest-neighbour lookup in a database written by 'dataset'.\n\n"
                      "An observation to look up: a real camera's image, or a run's last frame seen by the "
                      "camera 'dataset' uses (or by a database's own: --camera DIR):\n"
                      "  warp-cloth dataset hang --grasp all-corners --out db\n"
                      "  warp-cloth run hang --depth-out obs.png\n"
                      "  warp-cloth lookup db obs.png", "lookup")
    add(lookup, "database", help="the directory 'dataset' wrote")
    add(lookup, "image", help="a 16-bit depth PNG [mm] or an 8-bit silhouette PNG, as "
                                             "'warp-cloth run --depth-out/--silhouette-out' write")
    add(lookup, "-k", default=3, metavar="COUNT", help="how many nearest states to print")
    add(lookup, "--no-progress", action="store_true", help="hide the progress bar")
    return lookup


BUILT_IN = (add_scenes, add_run, add_search, add_dataset, add_lookup)


def build(extensions=()) -> argparse.ArgumentParser:
    """The ``warp-cloth`` parser; ``parser.command_parsers`` maps each command (and "" the top level) to its parser.

    ``extensions``: modules with ``register(commands)`` (adds subcommands to the subparsers action,
    each with ``set_defaults(handler=...)``) and/or ``add_flags(parsers)`` (flags on the parsers of
    ``command_parsers``), called in order after the built-in commands.
    """
    parser = Parser(prog="warp-cloth", formatter_class=HelpFormatter,
                    description="Simulate cloth handled by robot arms (mass-spring model on NVIDIA Warp). "
                                "With no command, runs the seed paper's hanging experiment and writes hang.usd.")
    commands = parser.add_subparsers(dest="command")
    for add_command in BUILT_IN:
        add_command(commands)
    for extension in extensions:
        if hasattr(extension, "register"):
            extension.register(commands)
    parser.command_parsers = {"": parser, **commands.choices}
    for extension in extensions:
        if hasattr(extension, "add_flags"):
            extension.add_flags(parser.command_parsers)
    add_cli_flags(parser, parser.command_parsers)
    add(parser, "--version", action="version", version=f"%(prog)s {_version()}",
        help="print warp-cloth's version and exit")
    for command in parser.command_parsers.values():
        add(command, "--debug", action="store_true", default=False if command is parser else argparse.SUPPRESS,
            help="show the traceback of an error")
    return parser


def _version() -> str:
    """The installed package's version, else (a source tree run without installing) pyproject.toml's."""
    from importlib import metadata
    from pathlib import Path

    try:
        return metadata.version("warp-cloth")
    except metadata.PackageNotFoundError:
        pass
    pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
    try:
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # pragma: no cover - Python 3.10
            import tomli as tomllib
        return str(tomllib.loads(pyproject.read_text())["project"]["version"])
    except (OSError, KeyError, ValueError):
        return "unknown (not installed, and no pyproject.toml beside the package)"
