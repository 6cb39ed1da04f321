"""The ``warp-cloth`` subcommands' handlers: ``run``, ``search``, ``dataset``, ``lookup``, ``scenes``.

Each takes the parsed ``args`` (warp_cloth.cli_parser made them) and prints what it did; an error
is raised (``main`` prints it as one line). Output names follow the scene: ``run pinned`` writes
``pinned.usd``, ``search hang`` writes ``hang_best.usd``.
"""

from __future__ import annotations

import json
from pathlib import Path

from ._validate import did_you_mean
from .cli_errors import check_output, flag_words
from .cli_options import (
    DEFAULT_TASK_METRICS,
    TASK_METRICS,
    USD_SUFFIXES,
    WORLD_METRICS,
    _values,
    grasp_candidates,
    solver_options,
)
from .errors import WarpClothError
from .options import FIELDS

__all__ = ["HANDLERS", "dataset_command", "lookup_command", "run_command", "scene_path", "scenes_command",
           "search_command"]

DATASET_HEIGHT = 0.6
"""The dataset's lift height [m] when neither --height nor the scene's hang task says (its camera follows it)."""


def scene_path(name: str) -> Path:
    """A built-in scene's file, or ``name`` itself if it is a .toml file's path."""
    from .scenefile import builtin_scene_files

    builtins = builtin_scene_files()
    if name in builtins:
        return builtins[name]
    if name.endswith(".toml"):
        return Path(name)
    raise WarpClothError(f"unknown scene {name!r}: use one of {', '.join(builtins)} or a .toml scene file"
                         f"{did_you_mean(name, builtins)}")


def _scene_or_file(name: str) -> Path:
    from .scenefile import builtin_scene_files

    return builtin_scene_files().get(name, Path(name))


def _executor(address):
    if address is None or not isinstance(address, str):  # None, or --workers' ProcessPool (warp_cloth.cli_workers)
        return address
    from .executors import RayExecutor

    try:
        return RayExecutor(address)
    except WarpClothError:
        raise
    except Exception as error:  # Ray's own message ("Invalid address format", "Module: ftp does not exist")
        reason = " ".join(str(error).split()).rstrip(":. ")
        raise WarpClothError(f"--ray {address!r}: {reason}; give local, auto, HOST:PORT or ray://HOST:10001") from None


def scenes_command(args) -> None:
    from .scenefile import builtin_scene_files, describe

    files = builtin_scene_files()
    if args.show is not None:
        if args.show not in files:
            raise WarpClothError(f"--show {args.show}: no such built-in scene; scenes: {', '.join(files)}")
        print(files[args.show].read_text(), end="")
        return
    for name, path in files.items():
        print(f"{name:8} {describe(path)}")
    print("\nwarp-cloth scenes --show NAME prints a scene file; warp-cloth run NAME (or FILE.toml) runs it.")


def dataset_command(args) -> None:
    from . import dataset
    from .materials import PRESETS
    from .scenefile import load_scene_file

    check_output(args.out, "--out", folder=True)
    names = [n.strip() for n in args.materials.split(",") if n.strip()]
    unknown = [n for n in names if n not in PRESETS]
    if unknown or not names:
        raise WarpClothError(f"--materials {args.materials}: {', '.join(unknown) or 'no name'} is no material "
                             f"preset; presets: {', '.join(sorted(PRESETS))}")
    path = _scene_or_file(args.garment)
    # A Hang task lifts the cloth off a table: lay the garment flat whatever its scene does with it.
    scene_file = load_scene_file(path, cloth_overrides={"plane": "xy", "origin": [0.0, 0.0, 0.0]})
    cloth = scene_file.cloth
    dt = FIELDS["time.dt"].spec.parse("--dt", args.dt) if args.dt is not None else scene_file.solver.get("dt", "auto")
    grasps = grasp_candidates(cloth, args.grasp)
    # A scene whose task is a hang gives its options (arm height, speed, hold...): its runs are the database's.
    hang = _hang_options(scene_file)
    height = args.height if args.height is not None else hang.pop("height", DATASET_HEIGHT)
    hang.pop("height", None)
    entries = dataset.generate(cloth, args.out, grasps=grasps, materials={n: PRESETS[n] for n in names},
                               camera=_hang_camera(cloth, hang, height), height=height, duration=args.duration,
                               dt=dt, batch_size=args.batch_size, device=args.device,
                               progress=not args.no_progress, executor=_executor(args.ray), **hang)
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

    # The database first: a missing one is the likelier mistake, and its error says more.
    dataset.check_database(args.database)
    image = read_png(args.image)
    found = dataset.lookup(args.database, **({"silhouette": image} if image.dtype == bool else {"depth": image}),
                           k=args.k, progress=not args.no_progress)
    for rank, entry in enumerate(found, start=1):
        print(f"{rank}: grasp {entry['grasp']}, material {entry['material']}, distance {entry['distance']:.4g} "
              f"({entry['file']})")
def search_command(args) -> None:
    import itertools

    from ._atomic import write_text
    from .grasp_search import METRIC_DIRECTIONS, search
    from .scenefile import check_task_value, load_scene_file

    path = _scene_or_file(args.scene)
    out = check_output(args.out or f"{path.stem}_best.usd", "--out", suffixes=USD_SUFFIXES)
    if args.json_path:
        check_output(args.json_path, "--json")
    scene_file = load_scene_file(path)
    make = scene_file.task_factory()
    kind = scene_file.task_table.get("kind")
    metric = DEFAULT_TASK_METRICS[kind] if args.metric is None else args.metric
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
                    progress=not args.no_progress, executor=_executor(args.ray), options=options,
                    **_refinement_arguments(args))
    worlds = len(candidates)
    print(f"scene {path.stem}: {worlds} candidates in batches of up to {args.batch_size} worlds, "
          f"{result.wall_time_s:.2f} s")
    print(flag_words(result.format_table(args.top), getattr(args, "command_parser", None)))
    if all(row["failed"] for row in result.table):
        raise WarpClothError(f"every candidate failed ({worlds}); the first: {result.table[0]['reason']}")
    refined = result.refinement
    if refined is None:
        best = result.replay(usd=str(out), progress=not args.no_progress)
        print(f"best {result.best['candidate']}: {metric} {result.best['score']:.5g} "
              f"(replayed alone: {best.metrics[metric]:.5g}); wrote {out}")
    else:  # the refined paths' run is what --out gets
        row = result.best
        best = result.replay(usd=str(out), progress=not args.no_progress, task=refined["task"])
        kept = sum(step["accepted"] for step in refined["steps"])
        print(f"best {row['candidate']}: {metric} {refined['batched_score']:.5g} batched -> "
              f"{best.metrics[metric]:.5g} refined (gain {refined['gain']:.5g}; {kept} of {len(refined['steps'])} "
              f"gradient steps kept, {refined['wall_time_s']:.1f} s); wrote {out}")
    if args.json_path:
        keys = ("rank", "index", "candidate", "score", "failed", "reason")
        rows = [{k: row[k] for k in keys} for row in result.table]
        write_text(args.json_path, json.dumps({"metric": metric, "rows": rows}, indent=2, default=str) + "\n")
        print(f"wrote the ranking to {args.json_path}")


def _refinement_arguments(args) -> dict:
    """search()'s method keywords: --method, and --gradient-steps / --gradient-step-size when given (read as
    numbers by cli_options.check_values; search() refuses them without --method gradient)."""
    keywords = {"method": args.method}
    keywords.update({name: getattr(args, name) for name in ("gradient_steps", "gradient_step_size")
                     if getattr(args, name) is not None})
    return keywords


def run_command(args):
    """Run one scene (a task to its end), print its summary, write its USD (and observation images); returns
    the RunResult (every frame's positions kept when observation images are asked for or ``args.keep_frames``)."""
    from ._atomic import write_text
    from .scenefile import load_scene_file
    from .simulator import Simulator

    path = scene_path(args.garment or args.scene)
    out = str(check_output(args.out or f"{path.stem}.usd", "--out", suffixes=USD_SUFFIXES))
    if args.json_path:
        check_output(args.json_path, "--json")
    images = {flag: check_output(target, flag, suffixes=(".png",)) for flag, target in
              (("--depth-out", args.depth_out), ("--silhouette-out", args.silhouette_out)) if target}
    if args.camera is not None and not images:
        raise WarpClothError("--camera sets the camera of --depth-out or --silhouette-out: give one of them")
    overrides = {k: v for k, v in (("spacing", args.spacing), ("layers", args.layers)) if v is not None}
    scene_file = load_scene_file(path, cloth_overrides=overrides,
                                 override_labels={"spacing": "--spacing", "layers": "--layers"})
    camera = _observation_camera(args.camera, scene_file) if images else None
    options = solver_options(args, scene_file.solver)
    keep_frames = bool(images) or bool(getattr(args, "keep_frames", False))
    fps = args.fps if args.fps is not None else scene_file.run.get("fps", 30.0)
    duration = args.duration if args.duration is not None else scene_file.run.get("duration")
    if scene_file.task is not None:
        result = scene_file.task.run(dt=options.time.dt, fps=fps, usd=out, duration=duration, keep_frames=keep_frames,
                                     progress=not args.no_progress, device=args.device, options=options)
    else:
        sim = Simulator(scene_file.scene, options=options, device=args.device)
        result = sim.run(duration=duration if duration is not None else 4.0, fps=fps, usd=out,
                         keep_frames=keep_frames, progress=not args.no_progress)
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
    if images:
        _write_observation(result, camera, images, args.device)
    if args.json_path:
        write_text(args.json_path, json.dumps(m, indent=2, sort_keys=True) + "\n")
        print(f"wrote metrics to {args.json_path}")
    return result


def _observation_camera(database, scene_file):
    """``--camera DIR``'s database camera, else the one ``warp-cloth dataset`` makes for this scene's cloth and
    hang task (its lift height, else the dataset's default)."""
    from . import dataset

    if database is not None:
        index = Path(database) / dataset.INDEX_NAME
        if not index.is_file():
            raise WarpClothError(f"--camera {database}: no {dataset.INDEX_NAME} there; give the folder "
                                 "'warp-cloth dataset' wrote")
        try:
            return dataset.load_camera(database)
        except (ValueError, KeyError, TypeError) as error:
            raise WarpClothError(f"--camera {database}: {index} holds no camera ({type(error).__name__}: "
                                 f"{error})") from None
    hang = _hang_options(scene_file)
    return _hang_camera(scene_file.cloth, hang, hang.get("height", DATASET_HEIGHT))


def _hang_options(scene_file) -> dict:
    """The scene's hang task options but its grasp (the dataset varies it), or none for another scene."""
    table = scene_file.task_table
    return {k: v for k, v in table.items() if k not in ("kind", "grasp")} if table.get("kind") == "hang" else {}


def _hang_camera(cloth, hang: dict, height: float):
    """The camera ``warp-cloth dataset`` renders a hang of ``cloth`` with: ``dataset.default_camera`` for its
    width along x, the task's table height and the lift ``height`` [m]."""
    import numpy as np

    from . import dataset

    return dataset.default_camera(float(np.ptp(cloth.positions[:, 0])), table_height=hang.get("table_height", 0.7),
                                  height=height)


def _write_observation(result, camera, images: dict, device) -> None:
    """The last frame's cloth (world 0) as the dataset renders it: depth [m] and silhouette (depth > 0)."""
    from .vision import render_depth, write_png

    n = result.cloth.particle_count
    points = result.positions[-1][:n]
    depth = render_depth((points, result.cloth.faces), camera, device=device)
    for flag, target in images.items():
        write_png(target, depth if flag == "--depth-out" else depth > 0)
        print(f"wrote the last frame's {'depth image' if flag == '--depth-out' else 'silhouette'} "
              f"({camera.width} x {camera.height}) to {target}")


HANDLERS = {"scenes": scenes_command, "run": run_command, "search": search_command, "dataset": dataset_command,
            "lookup": lookup_command}
"""Each built-in command's handler, by the name its parser's ``handler`` default gives."""
