"""The ``warp-cloth`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import WarpClothError

SCENE_HELP = {
    "hang": "the paper's Table I 10x5 cloth (80 mm) held by one corner 1 m above a table",
    "towel": "a cotton towel hung by its two top corners",
    "shirt": "a two-layer cotton shirt hung by its shoulders",
    "pants": "two-layer denim pants hung by the waist corners",
    "lift": "the Table I cloth on a table, one corner lifted 0.6 m by a UR5 (Hang task)",
    "spread": "the Table I cloth laid slack, pulled flat by two UR5 arms (Spread task)",
    "fold": "the Table I cloth folded in half by two UR5 arms (Fold task)",
}
BUILTIN_SCENES = tuple(SCENE_HELP)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    run.add_argument("scene", nargs="?", default="hang",
                     help="built-in scene (see 'warp-cloth scenes'): 'hang' is the paper's Table I 10x5 cloth hung "
                          "by one corner; 'towel', 'shirt', 'pants' hang a garment; 'lift', 'spread', 'fold' are "
                          "robot tasks; or a TOML scene file (its [solver] and [run] options apply)")
    run.add_argument("--garment", choices=("towel", "shirt", "pants"), default=None,
                     help="hang this garment instead of the paper's cloth (same as naming it as the scene)")
    run.add_argument("--spacing", type=float, default=0.04, help="garment lattice spacing [m]")
    run.add_argument("--layers", type=int, default=2, choices=(1, 2), help="garment layers (2: front and back sewn)")
    run.add_argument("--out", default=None, help="USD file to write (.usd, .usda or .usdc); default SCENE.usd")
    run.add_argument("--duration", type=float, default=4.0, help="simulated time [s]")
    run.add_argument("--fps", type=float, default=30.0, help="frames per second written to USD")
    run.add_argument("--dt", default=None,
                     help="substep [s] or 'auto' (half the stability estimate); default 1e-3 for 'hang', auto else")
    run.add_argument("--integrator", default="symplectic_euler",
                     choices=("symplectic_euler", "explicit_euler", "rk4", "implicit_euler"),
                     help="time integration scheme")
    run.add_argument("--force", action="store_true",
                     help="run even if --dt is beyond twice the integrator's stable-step estimate")
    run.add_argument("--strain-limit", default="0.1",
                     help="Provot's tau: max spring stretch above rest length (0.1 = 10%%); 'none' turns it off")
    run.add_argument("--strain-limit-iterations", type=int, default=8, help="Gauss-Seidel sweeps per substep")
    run.add_argument("--device", default=None, help="Warp device: cpu, cuda, cuda:0 (default: Warp's default)")
    run.add_argument("--json", dest="json_path", default=None, metavar="PATH", help="also write the metrics as JSON")
    run.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def _strain_limit(text: str):
    if text.lower() in ("none", "off"):
        return None
    try:
        return float(text)
    except ValueError:
        raise WarpClothError(f"--strain-limit must be a number or 'none', got {text!r}") from None


def _time_step(text, default):
    if text is None:
        return default
    if text == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise WarpClothError(f"--dt must be a number [s] or 'auto', got {text!r}") from None


def _run_scene_file(args, out):
    from .scenefile import load_scene_file
    from .simulator import Simulator

    scene_file = load_scene_file(args.scene)
    solver = dict(scene_file.solver)
    dt = solver.pop("dt", "auto")
    if scene_file.task is not None:
        return scene_file.task.run(dt=dt, fps=scene_file.run.get("fps", args.fps), usd=out, device=args.device,
                                   **solver)
    sim = Simulator(scene_file.scene, dt=dt, device=args.device, **solver)
    return sim.run(duration=scene_file.run.get("duration", args.duration), fps=scene_file.run.get("fps", args.fps),
                   usd=out, progress=not args.no_progress)


def run_command(args) -> dict:
    import warp as wp  # keep `--help` fast

    from ._atomic import write_text
    from .experiments import TASK_SCENES, garment_hanging_scene, seed_hanging_scene, seed_task
    from .simulator import Simulator

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # no per-module load timings in the summary
    options = {"integrator": args.integrator, "strain_limit": _strain_limit(args.strain_limit),
               "strain_limit_iterations": args.strain_limit_iterations, "device": args.device, "force": args.force}
    if args.scene.endswith(".toml"):
        name = Path(args.scene).stem
        out = args.out or f"{name}.usd"
        result = _run_scene_file(args, out)
    elif args.scene not in BUILTIN_SCENES:
        raise WarpClothError(f"unknown scene {args.scene!r}: use one of {list(BUILTIN_SCENES)} or a .toml file")
    elif args.scene in TASK_SCENES:
        name = args.scene
        out = args.out or f"{name}.usd"
        task = seed_task(args.scene)
        result = task.run(dt=_time_step(args.dt, default=1.0e-3), fps=args.fps, usd=out, **options)
    else:
        garment = args.garment or (args.scene if args.scene != "hang" else None)
        name = garment or "hang"
        scene = seed_hanging_scene() if garment is None else garment_hanging_scene(garment, spacing=args.spacing,
                                                                                   layers=args.layers)
        out = args.out or f"{name}.usd"
        dt = _time_step(args.dt, default=1.0e-3 if garment is None else "auto")
        sim = Simulator(scene, dt=dt, **options)
        result = sim.run(duration=args.duration, fps=args.fps, usd=out, progress=not args.no_progress)
    m = result.metrics
    print(f"scene {name}: {m['particles']} particles, {m['springs']} springs on {m['device']}")
    print(f"simulated {m['sim_time_s']:.3f} s in {m['steps']} steps of {m['dt']:g} s ({m['integrator']}), "
          f"wall {m['wall_time_s']:.2f} s ({m['time_per_step_s'] * 1e6:.1f} us/step)")
    print(f"max strain {m['max_strain']:.4f}, lowest point z = {m['lowest_z']:.3f} m, "
          f"max speed {m['max_speed']:.3f} m/s")
    task_metrics = {k: m[k] for k in ("hang_height", "hang_width", "cleared_table", "coverage", "fold_error") if k in m}
    if task_metrics:
        print("task: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                   for k, v in task_metrics.items()))
    print(f"wrote {result.frames + 1} frames to {out}")
    if args.json_path:
        write_text(args.json_path, json.dumps(m, indent=2, sort_keys=True) + "\n")
        print(f"wrote metrics to {args.json_path}")
    return m


def main(argv=None) -> int:
    parser = _parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        argv = ["run"]
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if args.command == "scenes":
        from .scenefile import builtin_scene_files

        files = builtin_scene_files()
        if args.show is not None:
            if args.show not in files:
                print(f"warp-cloth: error: no scene file for {args.show!r}; files: {sorted(files)}", file=sys.stderr)
                return 1
            print(files[args.show].read_text(), end="")
            return 0
        for name, text in SCENE_HELP.items():
            print(f"{name:8} {text}")
        for name, path in files.items():
            print(f"{name:8} scene file {path.name} (warp-cloth scenes --show {name})")
        return 0
    try:
        run_command(args)
    except (WarpClothError, ValueError, OSError) as error:  # ValueError: robots.KinematicsError too
        print(f"warp-cloth: error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
