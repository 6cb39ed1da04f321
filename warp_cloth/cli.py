"""The ``warp-cloth`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import cli_preview
from ._validate import did_you_mean
from .cli_errors import Parser, UsageError, check_output, one_line
from .cli_options import (
    DEFAULT_TASK_METRICS,
    TASK_METRICS,
    USD_SUFFIXES,
    WORLD_METRICS,
    HelpFormatter,
    _values,
    add_option_flags,
    check_values,
    grasp_candidates,
    solver_options,
)
from .errors import WarpClothError
from .options import FIELDS

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    """The ``warp-cloth`` argument parser; ``parser.command_parsers`` maps each command to its parser."""
    parser = Parser(
        prog="warp-cloth",
        description="Simulate cloth handled by robot arms (mass-spring model on NVIDIA Warp). "
                    "With no command, runs the seed paper's hanging experiment and writes hang.usd.",
    )
    commands = parser.add_subparsers(dest="command")
    scenes = commands.add_parser("scenes", help="list the built-in scenes",
                                 description="List the built-in scenes, or print one's scene file.")
    scenes.add_argument("--show", metavar="NAME", default=None,
                        help="print a built-in scene file (a starting point for your own TOML scene)")
    run = commands.add_parser(
        "run", help="run a built-in scene and write USD",
        description="Run a built-in scene, show a progress bar, print a summary and write a USD file.",
        formatter_class=HelpFormatter,
    )
    run.add_argument("scene", nargs="?", default="hang",
                     help="a built-in scene (see 'warp-cloth scenes'; 'hang' is the paper's experiment, lifted by a "
                          "UR5) or a TOML scene file. Options given here override the file's")
    run.add_argument("--garment", choices=("towel", "shirt", "pants"), default=None,
                     help="hang this garment (the same as naming its scene)")
    run.add_argument("--spacing", default=None, help="override the cloth's lattice spacing [m]")
    run.add_argument("--layers", type=int, default=None, choices=(1, 2),
                     help="override a shirt's or pants' layers (2: front and back sewn)")
    run.add_argument("--out", default=None, help="USD file to write (.usd, .usda or .usdc); default SCENE.usd")
    run.add_argument("--duration", default=None,
                     help="simulated time [s] (default: the scene's; a task runs to its end)")
    run.add_argument("--fps", default=None, help="frames per second written to USD (default 30)")
    run.add_argument("--device", default=None, help="Warp device: cpu, cuda, cuda:0 (default: Warp's default)")
    run.add_argument("--json", dest="json_path", default=None, metavar="PATH", help="also write the metrics as JSON")
    run.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    cli_preview.add_arguments(run)
    add_option_flags(run)
    search = commands.add_parser(
        "search", help="rank candidate grasps (or other task options) of a task scene",
        description="Simulate candidate grasps of a task scene together, as worlds of one batch, print the "
                    "ranking and write the best candidate's run to USD.",
        formatter_class=HelpFormatter,
    )
    search.add_argument("scene", nargs="?", default="hang", help="a built-in task scene or a TOML file with a [task]")
    search.add_argument("--grasp", default=None,
                        help="hang's grasp candidates: all-corners, edges, grid (every particle), grid:K (every "
                             "K-th along each side), or names/indices separated by commas")
    search.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2",
                        help="another task option to vary (numbers or names; A+B is a pair, as in "
                             "grasps=bottom_left+bottom_right,top_left+top_right); several multiply out")
    search.add_argument("--metric", default=None, help="the task metric to rank by (default: the task's own)")
    direction = search.add_mutually_exclusive_group()
    direction.add_argument("--maximize", dest="maximize", action="store_const", const=True, default=None,
                           help="larger metric is better (default: known for the tasks' own metrics)")
    direction.add_argument("--minimize", dest="maximize", action="store_const", const=False,
                           help="smaller metric is better")
    search.add_argument("--batch-size", default=1024, help="worlds per batched run")
    search.add_argument("--top", default=20, help="rows of the ranking to print")
    search.add_argument("--out", default=None, help="USD file for the best candidate's replay (default SCENE_best.usd)")
    search.add_argument("--duration", default=None, help="simulated time [s] (default: the task's)")
    search.add_argument("--device", default=None, help="Warp device: cpu, cuda, cuda:0")
    search.add_argument("--json", dest="json_path", default=None, metavar="PATH", help="also write the ranking as JSON")
    search.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    search.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run the batches on a Ray cluster: 'local' starts one here, or a cluster address")
    add_option_flags(search, exclude={"divergence.policy": "a search freezes a candidate that diverges and "
                                                           "ranks the rest (it fails alone)"})
    dataset = commands.add_parser(
        "dataset", help="write a database of simulated states (grasps x materials) with depth images",
        description="Hang a garment by every chosen grasp point with every chosen material (batched), and write "
                    "each final state, depth image and silhouette as .npz files plus index.json.",
        formatter_class=HelpFormatter,
    )
    dataset.add_argument("garment", nargs="?", default="towel",
                         help="a built-in scene (towel, shirt, pants, ...) or a TOML file; its [cloth] is laid flat")
    dataset.add_argument("--grasp", default="all-corners", help="as for 'search': all-corners, edges, grid:K, names")
    dataset.add_argument("--materials", default="seed_table_i", help="material presets, separated by commas")
    dataset.add_argument("--height", default=0.6, help="lift height [m]")
    dataset.add_argument("--out", default="dataset", help="directory to write (a stopped run resumes there)")
    dataset.add_argument("--batch-size", default=256, help="worlds per batched run")
    dataset.add_argument("--dt", default="auto", help=f"substep: {FIELDS['time.dt'].spec.describe()}")
    dataset.add_argument("--device", default=None)
    dataset.add_argument("--no-progress", action="store_true")
    dataset.add_argument("--ray", default=None, metavar="ADDRESS",
                         help="run the batches on a Ray cluster: 'local' starts one here, or a cluster address")
    lookup = commands.add_parser("lookup", help="find the database states nearest to a depth or silhouette PNG",
                                 description="Nearest-neighbour lookup in a database written by 'dataset'.")
    lookup.add_argument("database", help="the directory 'dataset' wrote")
    lookup.add_argument("image", help="a PNG: 16-bit depth [mm] or a silhouette")
    lookup.add_argument("-k", default=3, help="how many nearest states to print")
    parser.command_parsers = {"scenes": scenes, "run": run, "search": search, "dataset": dataset, "lookup": lookup}
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    for command in parser.command_parsers.values():
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help="show the traceback of an error")
    return parser


def _executor(address):
    if address is None:
        return None
    from .executors import RayExecutor

    return RayExecutor(address)


def dataset_command(args) -> None:
    from . import dataset
    from .materials import PRESETS
    from .scenefile import builtin_scene_files, load_scene_file

    check_output(args.out, "--out", folder=True)
    dt = FIELDS["time.dt"].spec.parse("--dt", args.dt)
    names = [n.strip() for n in args.materials.split(",") if n.strip()]
    unknown = [n for n in names if n not in PRESETS]
    if unknown or not names:
        raise WarpClothError(f"--materials {args.materials}: {', '.join(unknown) or 'no name'} is no material "
                             f"preset; presets: {', '.join(sorted(PRESETS))}")
    builtins = builtin_scene_files()
    path = builtins.get(args.garment, Path(args.garment))
    # A Hang task lifts the cloth off a table: lay the garment flat whatever its scene does with it.
    cloth = load_scene_file(path, cloth_overrides={"plane": "xy", "origin": [0.0, 0.0, 0.0]}).cloth
    grasps = grasp_candidates(cloth, args.grasp)
    entries = dataset.generate(cloth, args.out, grasps=grasps, materials={n: PRESETS[n] for n in names},
                               height=args.height, dt=dt, batch_size=args.batch_size,
                               device=args.device, progress=not args.no_progress, executor=_executor(args.ray))
    failed = json.loads((Path(args.out) / dataset.INDEX_NAME).read_text()).get("failed", [])
    if failed and not entries:
        first = failed[0]
        if isinstance(first, dict):
            first = f"grasp {first.get('grasp')}, material {first.get('material')}: {first.get('reason')}"
        raise WarpClothError(f"every state failed ({len(failed)}; see {Path(args.out) / dataset.INDEX_NAME}); "
                             f"the first: {first}")
    print(f"{len(entries)} states of {cloth.name} ({len(grasps)} grasps x {len(names)} materials) in {args.out}"
          + (f"; {len(failed)} failed (see index.json)" if failed else ""))


def lookup_command(args) -> None:
    from . import dataset
    from .vision import read_png

    image = read_png(args.image)
    found = dataset.lookup(args.database, **({"silhouette": image} if image.dtype == bool else {"depth": image}),
                           k=args.k)
    for rank, entry in enumerate(found, start=1):
        print(f"{rank}: grasp {entry['grasp']}, material {entry['material']}, distance {entry['distance']:.4g} "
              f"({entry['file']})")


def search_command(args) -> None:
    import itertools

    from ._atomic import write_text
    from .grasp_search import METRIC_DIRECTIONS, search
    from .scenefile import builtin_scene_files, check_task_value, load_scene_file

    builtins = builtin_scene_files()
    path = Path(args.scene) if args.scene not in builtins else builtins[args.scene]
    out = check_output(args.out or f"{path.stem}_best.usd", "--out", suffixes=USD_SUFFIXES)
    if args.json_path:
        check_output(args.json_path, "--json")
    scene_file = load_scene_file(path)
    make = scene_file.task_factory()
    kind = scene_file.task_table.get("kind")
    metric = args.metric or DEFAULT_TASK_METRICS[kind]
    if metric not in TASK_METRICS[kind] + WORLD_METRICS:
        raise WarpClothError(f"--metric {metric} is no metric of the {kind} task; the metrics: "
                             f"{', '.join(TASK_METRICS[kind] + WORLD_METRICS)}")
    if args.maximize is None and metric not in METRIC_DIRECTIONS:
        raise WarpClothError(f"say whether --metric {metric} is better large or small: give --maximize or --minimize")
    axes = []
    if args.grasp is not None or kind == "hang":
        if kind != "hang":
            raise WarpClothError("--grasp varies the hang task's grasp; use --vary for other tasks' options")
        axes.append(("grasp", grasp_candidates(scene_file.cloth, args.grasp or "all-corners")))
    for item in args.vary:
        key, _, text = item.partition("=")
        key = key.strip()
        if not key or not text.strip():
            raise WarpClothError(f"--vary takes KEY=V1,V2,..., got {item!r}")
        values = _values(text)
        for value in values:
            check_task_value(kind, key, value, scene_file.cloth, f"--vary {key}")
        axes.append((key, values))
    if not axes:
        raise WarpClothError("nothing to search over: give --grasp (hang) or --vary KEY=V1,V2")
    candidates = [dict(zip([k for k, _ in axes], combo, strict=True))
                  for combo in itertools.product(*[v for _, v in axes])]
    keys = [k for k, _ in axes]
    if len(set(keys)) != len(keys):
        raise WarpClothError(f"--vary {keys[-1]} is given twice (--grasp varies grasp): give each option once")
    options = solver_options(args, scene_file.solver)
    result = search(make, candidates, metric=metric, maximize=args.maximize,
                    device=args.device, batch_size=args.batch_size, duration=args.duration, dt=options.time.dt,
                    progress=not args.no_progress, executor=_executor(args.ray), options=options)
    worlds = len(candidates)
    print(f"scene {path.stem}: {worlds} candidates in batches of up to {args.batch_size} worlds, "
          f"{result.wall_time_s:.2f} s")
    print(result.format_table(args.top))
    if all(row["failed"] for row in result.table):
        raise WarpClothError(f"every candidate failed ({worlds}); the first: {result.table[0]['reason']}")
    best = result.replay(usd=str(out))
    print(f"best {result.best['candidate']}: {metric} {result.best['score']:.5g} "
          f"(replayed alone: {best.metrics[metric]:.5g}); wrote {out}")
    if args.json_path:
        keys = ("rank", "index", "candidate", "score", "failed", "reason")
        rows = [{k: row[k] for k in keys} for row in result.table]
        write_text(args.json_path, json.dumps({"metric": metric, "rows": rows}, indent=2, default=str) + "\n")
        print(f"wrote the ranking to {args.json_path}")


def run_command(args) -> dict:
    from ._atomic import write_text
    from .scenefile import builtin_scene_files, load_scene_file
    from .simulator import Simulator

    name = args.garment or args.scene
    builtins = builtin_scene_files()
    if name.endswith(".toml"):
        path = Path(name)
    elif name in builtins:
        path = builtins[name]
    else:
        raise WarpClothError(f"unknown scene {name!r}: use one of {sorted(builtins)} or a .toml scene file")
    out = str(check_output(args.out or f"{path.stem}.usd", "--out", suffixes=USD_SUFFIXES))
    if args.json_path:
        check_output(args.json_path, "--json")
    keep_frames = cli_preview.check(args)
    overrides = {k: v for k, v in (("spacing", args.spacing), ("layers", args.layers)) if v is not None}
    scene_file = load_scene_file(path, cloth_overrides=overrides,
                                 override_labels={"spacing": "--spacing", "layers": "--layers"})
    options = solver_options(args, scene_file.solver)
    fps = args.fps if args.fps is not None else scene_file.run.get("fps", 30.0)
    duration = args.duration if args.duration is not None else scene_file.run.get("duration")
    if scene_file.task is not None:
        result = scene_file.task.run(dt=options.time.dt, fps=fps, usd=out, duration=duration,
                                     progress=not args.no_progress, device=args.device, options=options,
                                     keep_frames=keep_frames)
    else:
        sim = Simulator(scene_file.scene, options=options, device=args.device)
        result = sim.run(duration=duration if duration is not None else 4.0, fps=fps, usd=out,
                         progress=not args.no_progress, keep_frames=keep_frames)
    m = result.metrics
    if result.failed:  # the one world stopped (on_divergence freeze): nothing of this run is worth keeping
        raise WarpClothError(f"the run failed: {'; '.join(str(r) for r in result.failed.values())}")
    print(f"scene {path.stem}: {m['particles']} particles, {m['springs']} springs on {m['device']}")
    print(f"simulated {m['sim_time_s']:.3f} s in {m['steps']} steps of {m['dt']:g} s ({m['integrator']}), "
          f"wall {m['wall_time_s']:.2f} s ({m['time_per_step_s'] * 1e6:.1f} us/step)")
    print(f"max strain {m['max_strain']:.4f}, lowest point z = {m['lowest_z']:.3f} m, "
          f"max speed {m['max_speed']:.3f} m/s")
    task_metrics = {k: m[k] for k in ("hang_height", "hang_width", "cleared_table", "coverage", "fold_error") if k in m}
    if task_metrics:
        print("task: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                   for k, v in task_metrics.items()))
    print(f"wrote {result.frames + 1} frames to {out}")
    cli_preview.handle(args, result)
    if args.json_path:
        write_text(args.json_path, json.dumps(m, indent=2, sort_keys=True) + "\n")
        print(f"wrote metrics to {args.json_path}")
    return m


def _warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line each (``warp-cloth: warning: ...``), not Python's two."""
    print(f"warp-cloth: warning: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv=None) -> int:
    """Run the command line on ``argv`` (default sys.argv); returns the exit status: 0, 1 for an error or a
    run whose every job failed, 2 for a command line argparse refuses, 130 when interrupted."""
    import traceback
    import warnings

    parser = _parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    if not [a for a in argv if a != "--debug"]:
        argv = [*argv, "run"]
    command, targets = parser, {}
    try:
        args, unknown = parser.parse_known_args(argv)
        command = parser.command_parsers.get(args.command, parser)
        if unknown:
            flags = [flag for action in command._actions for flag in action.option_strings]
            hint = did_you_mean(unknown[0].partition("=")[0], flags)
            command.error(f"unrecognized arguments: {' '.join(unknown)}{hint}")
        if args.command is None:
            parser.print_help()
            return 2
        check_values(command, args)
        targets = {flag: getattr(args, dest) for flag, dest in (("--out", "out"), ("--json", "json_path"),
                                                                ("--preview", "preview"))
                   if getattr(args, dest, None)}
        with warnings.catch_warnings():
            warnings.showwarning = _warning
            return _command(args)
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


def _command(args) -> int:
    if args.command != "scenes":
        import warp as wp  # here, to keep `--help` and `scenes` fast

        wp.config.quiet = True
        wp.config.log_level = wp.LOG_WARNING  # no per-module load timings in the output
    if args.command == "scenes":
        from .scenefile import builtin_scene_files, describe

        files = builtin_scene_files()
        if args.show is not None:
            if args.show not in files:
                raise WarpClothError(f"--show {args.show}: no such built-in scene; scenes: {', '.join(files)}")
            print(files[args.show].read_text(), end="")
            return 0
        for name, path in files.items():
            print(f"{name:8} {describe(path)}")
        print("\nwarp-cloth scenes --show NAME prints a scene file; warp-cloth run NAME (or FILE.toml) runs it.")
        return 0
    commands = {"search": search_command, "dataset": dataset_command, "lookup": lookup_command}
    commands.get(args.command, run_command)(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
