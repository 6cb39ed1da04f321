"""``warp-cloth envs``: list the environments, run a task's scripted policy once, or measure its success rate.

Listed in ``warp_cloth.cli.EXTENSIONS``: ``register(commands)`` adds the subcommand, whose parser's
``handler`` default is ``handle``. Nothing here imports gymnasium until a command needs it.
"""

from __future__ import annotations

import argparse

__all__ = ["handle", "register"]

_ACTIONS = {"picker": "[x, y, z, pick] per picker (SoftGym's PickerPickPlace)",
            "pick_place": "[pick_x, pick_y, place_x, place_y] per picker (after SoftGym's PickerQPG)",
            "gripper": "[dx, dy, dz, grip] per arm: UR5 / RV-M1 tool tips through IK (arm=, arm_bases=)"}


def register(commands) -> argparse.ArgumentParser:
    """Add the ``envs`` subcommand to ``commands`` (an argparse subparsers object); returns its parser."""
    from ..cli_parser import HelpFormatter, add

    parser = commands.add_parser(
        "envs", help="list the Gymnasium environments (wc.envs.make) and run their scripted baselines",
        description="List the environments; --demo NAME runs a task's scripted policy on one seeded episode; "
                    "--evaluate N measures its success rate over N seeded episodes.", formatter_class=HelpFormatter)
    parser.set_defaults(handler=handle)
    add(parser, "--demo", metavar="NAME", default=None, help="run NAME's scripted policy once")
    add(parser, "--evaluate", metavar="EPISODES", type=int, default=None,
        help="with --demo: the success rate over this many seeded episodes")
    add(parser, "--garment", default=None, metavar="NAME", shown="the task's first",
        help="with --demo: towel, shirt or pants (the garments `warp-cloth envs` lists for the task)")
    add(parser, "--envs", metavar="N", type=int, default=4, help="worlds per batch")
    add(parser, "--seed", type=int, default=0, shown="0", help="the first batch's seed")
    add(parser, "--device", default=None, shown="Warp's", help='Warp device ("cpu", "cuda:0")')
    add(parser, "--preview", default=None, metavar="PATH",
        help="with --demo: draw world 0's episode, one frame per step, as an animation (.gif; .mp4 with pip "
             "install 'warp-cloth[video]') or a contact sheet (.png)")
    add(parser, "--preview-size", default="640x480", metavar="WxH", help="the preview's frame size in pixels")
    return parser


def _listing() -> str:
    from .scripted import POLICIES
    from .tasks import TASKS

    lines = ["environments (wc.envs.make(name, num_envs, ...); scores after SoftGym where it has the task):"]
    for name, task in TASKS.items():
        summary = " ".join((task.__doc__ or "").split(".")[0].split())
        modes = "picker, pick_place, gripper" if task.supports_pick_place else "picker, gripper"
        lines.append(f"  {name:13} {summary}. actions: {modes}; garment=: {', '.join(task.garments)}; "
                     f"scripted: {POLICIES[name].__name__}")
    lines.append("actions:")
    lines += [f"  {name:13} {what}" for name, what in _ACTIONS.items()]
    lines.append("observations: keypoints, positions, pickers, depth, silhouette, points (or a list of them); "
                 "camera_noise=(m, rad) moves each world's camera")
    lines.append("warp-cloth envs --demo NAME [--evaluate EPISODES | --preview PATH] runs a task's scripted policy.")
    return "\n".join(lines)


def handle(args) -> int:
    """Run ``warp-cloth envs`` with parsed ``args``; prints to stdout, returns the exit status."""
    from .._output import check_device
    from ..cli_preview import _size
    from ..errors import ConfigurationError

    if args.device is not None:
        check_device(args.device, "device")
    _size(args.preview_size)  # a bad size is refused even without --preview, as `run` does
    if args.demo is None:
        if args.evaluate is not None:
            raise ConfigurationError("--evaluate needs --demo NAME: the task whose scripted policy to measure")
        if args.preview is not None:
            raise ConfigurationError("--preview needs --demo NAME: the task whose scripted episode to draw")
        if args.garment is not None:
            raise ConfigurationError("--garment needs --demo NAME: the task to run on that garment")
        print(_listing())
        return 0
    from .scripted import POLICIES, evaluate
    from .tasks import TASKS

    if args.demo not in TASKS:
        from .._validate import did_you_mean

        raise ConfigurationError(f"--demo {args.demo}: no such environment{did_you_mean(args.demo, list(TASKS))} "
                                 f"(environments: {', '.join(TASKS)})")
    garments = TASKS[args.demo].garments
    if args.garment is not None and args.garment not in garments:
        raise ConfigurationError(f"--garment {args.garment}: {args.demo} takes {', '.join(garments)}")
    garment = {"garment": args.garment or garments[0]}
    episodes = 1 if args.evaluate is None else args.evaluate
    if episodes < 1 or args.envs < 1:
        raise ConfigurationError("--evaluate and --envs must be at least 1")
    if args.preview is not None:
        if args.evaluate is not None and args.evaluate != 1:
            raise ConfigurationError(f"--preview draws one episode, not --evaluate {args.evaluate}: drop one of them")
        return _demo_preview(args, garment)
    result = evaluate(args.demo, episodes, num_envs=min(args.envs, episodes), seed=args.seed, device=args.device,
                      **garment)
    print(f"{args.demo} ({garment['garment']}) with {POLICIES[args.demo].__name__}: "
          f"{result['successes']}/{result['episodes']} episodes succeeded ({100 * result['success_rate']:.0f} %), "
          f"mean normalized performance "
          f"{result['normalized_performance']:.3f} (seeds from {args.seed})")
    return 0


def _demo_preview(args, garment: dict) -> int:
    """``--demo NAME --preview PATH``: one seeded episode in one world, drawn; the path is checked first."""
    import time

    from ..cli_preview import _size, check
    from .preview import record
    from .scripted import POLICIES

    check(args)  # a bad path, size or missing video extra fails before the episode runs
    width, height = _size(args.preview_size)
    recording = record(args.demo, seed=args.seed, device=args.device, **garment)
    print(f"{args.demo} ({garment['garment']}) with {POLICIES[args.demo].__name__}: the episode "
          f"{'succeeded' if recording.success else 'failed'} after {recording.steps} steps, normalized "
          f"performance {recording.normalized_performance:.3f} (seed {args.seed})")
    start = time.perf_counter()
    path = recording.preview(args.preview, width=width, height=height, device=args.device)
    kind = "contact sheet" if path.suffix.lower() == ".png" else f"{recording.frames.count} recorded frames"
    print(f"wrote the preview ({kind}, {width}x{height}) to {path} in {time.perf_counter() - start:.1f} s")
    return 0
