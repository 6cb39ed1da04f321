"""Environment steps per second of wc.envs against the number of worlds, beside a loop over one-world envs.

    python benchmarks/envs_throughput.py --device cpu --envs 1 4 16 64 --steps 3 --loop 4
    python benchmarks/envs_throughput.py --device cuda --envs 1 64 512 4096 8192 --loop 64 --out DIR
    python benchmarks/envs_throughput.py --device cuda --envs 8192 --goals --no-sweep --out DIR
    python benchmarks/envs_throughput.py --device cuda --envs 1 64 512 4096 --scoring --no-sweep --out DIR

Each size: ``make(task, N, action=...)``, one warm-up step, then ``--steps`` steps of random actions,
repeated ``--repeats`` times (median and spread printed; "measures": the share of the time in the
task's scores, ``_measure``: ClothFlatten's and Spread's from every world in one pass of the kernels
(warp_cloth.envs.scoring), the others' numpy per world), for self-collision off and on
(``--self-collision both``). The peer, measured in the same run and the same process: ``--loop``
separate one-world environments stepped one after another ("x loop"). An env step is one action:
PICKER_FRAMES frames of FRAME_TIME (1/60 s), each the Simulator's substeps (XPBD at 1/240 s: 4).

SoftGym's published figure is stated beside, not measured: about 55 frames/s for a 40-particle cloth
on an RTX 3080 (issue 20; SoftGym's issue 47), where a frame is one env step. ``--goals`` measures
the issue's two goals and prints each as a ratio (>= 1 meets it):

1. the aggregate env steps/s for a 40-particle cloth (an 8 x 5 towel) at the largest ``--envs``,
   against 1000 x SoftGym's 55 (55,000 env steps/s), self-collision on;
2. ClothFlatten with a 40 x 40 towel at ``--goal-envs`` worlds (the goal: 512), self-collision on,
   against 100,000 env steps/s.

``--scoring`` times ClothFlatten's two measures alone at each ``--envs``: the kernels for all worlds
against the numpy functions world by world (timed on ``--scoring-numpy`` worlds), checking they agree.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp
from common import describe_machine, write_results

import warp_cloth as wc
from warp_cloth.envs.actions import PICKER_FRAMES

SOFTGYM_FPS = 55.0  # frames (env steps) per second, 40-particle cloth, RTX 3080 (issue 20)
GOAL_SOFTGYM_FACTOR = 1000.0
GOAL_FLATTEN_RATE = 100_000.0  # env steps/s, ClothFlatten 40 x 40, 512 envs, self-collision on
FORTY = {"width": 0.28, "height": 0.16, "spacing": 0.04}  # 8 x 5 = 40 particles
FORTY_BY_FORTY = {"width": 0.39, "height": 0.39, "spacing": 0.01}  # 40 x 40 = 1600 particles


def options_for(task: str, cloth: dict, self_collision: bool, action: str) -> dict:
    extra = {"variations": 1} if task in ("ClothFlatten",) else {}
    return {**cloth, **extra, "action": action, "sim_options": {"self_collision": self_collision}}


def steps_per_second(env, steps: int, repeats: int, shares: list | None = None) -> list:
    """Env steps per second (num_envs x steps / wall time) of ``repeats`` runs of ``steps`` random steps;
    ``shares`` gets each run's fraction of the time spent in the task's host-side measures (``_measure``)."""
    env.reset(seed=0)
    env.action_space.seed(0)
    env.step(env.action_space.sample())  # warm: kernels loaded, graphs captured
    measure, spent = env._measure, [0.0]

    def timed(worlds):
        begin = time.perf_counter()
        result = measure(worlds)
        spent[0] += time.perf_counter() - begin
        return result

    env._measure = timed
    rates = []
    for _ in range(repeats):
        spent[0] = 0.0
        actions = [env.action_space.sample() for _ in range(steps)]
        wp.synchronize_device(env.sim.device)
        start = time.perf_counter()
        for action in actions:
            env.step(action)
        wp.synchronize_device(env.sim.device)
        wall = time.perf_counter() - start
        rates.append(env.num_envs * steps / wall)
        if shares is not None:
            shares.append(spent[0] / wall)
    env._measure = measure
    return rates


def loop_steps_per_second(task: str, count: int, device, steps: int, repeats: int, options: dict) -> list:
    """The peer: ``count`` one-world environments, each stepped in turn; env steps per second per repeat."""
    envs = [wc.envs.make(task, 1, device=device, **options) for _ in range(count)]
    for env in envs:
        env.reset(seed=0)
        env.action_space.seed(0)
        env.step(env.action_space.sample())
    rates = []
    for _ in range(repeats):
        wp.synchronize_device(envs[0].sim.device)
        start = time.perf_counter()
        for _ in range(steps):
            for env in envs:
                env.step(env.action_space.sample())
        wp.synchronize_device(envs[0].sim.device)
        rates.append(count * steps / (time.perf_counter() - start))
    for env in envs:
        env.close()
    return rates


def summary(rates: list) -> tuple:
    median = float(np.median(rates))
    return median, (max(rates) - min(rates)) / median if median > 0 else 0.0


def sweep(args, task: str, cloth: dict, self_collision: bool, rows: list) -> None:
    options = options_for(task, cloth, self_collision, args.action)
    probe = wc.envs.make(task, 1, device=args.device, **options)
    probe.reset(seed=0)
    particles = probe.sim.world_particles
    probe.close()
    loop, loop_spread = summary(loop_steps_per_second(task, args.loop, args.device, args.steps, args.repeats,
                                                      options))
    print(f"\n{task}, {particles} particles a world, action {args.action}, self-collision "
          f"{'on' if self_collision else 'off'}")
    print(f"peer: loop over {args.loop} one-world envs: {loop:.1f} env steps/s (spread {100 * loop_spread:.0f}%)")
    print(f"{'worlds':>8} {'env steps/s':>12} {'spread':>7} {'x loop':>7} {'frames/s':>11} {'x SoftGym':>9} "
          f"{'measures':>9}")
    for count in args.envs:
        env = wc.envs.make(task, count, device=args.device, **options)
        shares: list = []
        median, spread = summary(steps_per_second(env, args.steps, args.repeats, shares))
        env.close()
        share = float(np.median(shares))
        print(f"{count:8d} {median:12.1f} {100 * spread:6.0f}% {median / loop:7.2f} {median * PICKER_FRAMES:11.1f} "
              f"{median / SOFTGYM_FPS:9.2f} {100 * share:8.0f}%", flush=True)
        rows.append({"task": task, "particles": particles, "action": args.action, "self_collision": self_collision,
                     "worlds": count, "env_steps_per_s": round(median, 2), "spread": round(spread, 3),
                     "loop_envs": args.loop, "loop_env_steps_per_s": round(loop, 2),
                     "x_loop": round(median / loop, 3), "x_softgym": round(median / SOFTGYM_FPS, 3),
                     "measure_share": round(share, 3)})


def goals(args, rows: list) -> None:
    print(f"\nthe issue's goals (softgym: {SOFTGYM_FPS:g} frames/s, 40-particle cloth, RTX 3080; quoted, not measured)")
    largest = max(args.envs)
    env = wc.envs.make(args.task, largest, device=args.device, **options_for(args.task, FORTY, True, args.action))
    shares: list = []
    forty, spread = summary(steps_per_second(env, args.goal_steps, args.repeats, shares))
    forty_particles = env.sim.world_particles
    env.close()
    target = GOAL_SOFTGYM_FACTOR * SOFTGYM_FPS
    print(f"1. {args.task}, {forty_particles}-particle cloth, {largest} envs, self-collision on: {forty:.1f} env "
          f"steps/s (spread {100 * spread:.0f}%, {100 * np.median(shares):.0f}% in the measures) = "
          f"{forty / SOFTGYM_FPS:.1f} x SoftGym; goal 1000 x: ratio {forty / target:.3g}")
    env = wc.envs.make("ClothFlatten", args.goal_envs, device=args.device,
                       **options_for("ClothFlatten", FORTY_BY_FORTY, True, args.action))
    shares = []
    flatten, spread = summary(steps_per_second(env, args.goal_steps, args.repeats, shares))
    particles = env.sim.world_particles
    env.close()
    note = "" if args.goal_envs == 512 else f" (the goal is at 512 envs; measured at {args.goal_envs})"
    print(f"2. ClothFlatten, {particles} particles (40 x 40), {args.goal_envs} envs, self-collision on: "
          f"{flatten:.1f} env steps/s (spread {100 * spread:.0f}%, {100 * np.median(shares):.0f}% in the measures); "
          f"goal 100,000: ratio "
          f"{flatten / GOAL_FLATTEN_RATE:.3g}{note}")
    rows.append({"goal": "1000x_softgym", "task": args.task, "particles": forty_particles, "worlds": largest,
                 "env_steps_per_s": round(forty, 2), "ratio": round(forty / target, 5)})
    rows.append({"goal": "flatten_40x40_512", "task": "ClothFlatten", "particles": particles, "worlds": args.goal_envs,
                 "env_steps_per_s": round(flatten, 2), "ratio": round(flatten / GOAL_FLATTEN_RATE, 5)})


def crumpled(flat: np.ndarray, rng) -> np.ndarray:
    """A synthetic crumpled state (n, 3) [m]: a smooth random squeeze and twist about a random point, so
    faces overlap and turn over while edges stay about their rest length (as a dropped cloth's)."""
    centre = flat.mean(axis=0) + rng.normal(scale=0.03, size=3)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=2)
    d = flat[:, :2] - centre[:2]
    squeeze = 0.55 + 0.2 * np.sin(9.0 * flat[:, 0] + phase[0]) * np.cos(7.0 * flat[:, 1] + phase[1])
    angle = 2.0 * np.linalg.norm(d, axis=1)
    x = flat.copy()
    x[:, 0] = centre[0] + squeeze * (np.cos(angle) * d[:, 0] - np.sin(angle) * d[:, 1])
    x[:, 1] = centre[1] + squeeze * (np.sin(angle) * d[:, 0] + np.cos(angle) * d[:, 1])
    x[:, 2] += 0.02 * (1.0 + np.sin(11.0 * flat[:, 0] + phase[1]))
    return x


def scoring(args, rows: list) -> None:
    """ClothFlatten's two measures of W crumpled 40 x 40 towels: WorldScores (every world in one pass of the
    kernels) against the numpy functions world by world (timed on up to --scoring-numpy worlds, scaled)."""
    from warp_cloth.envs.garments import build, spacing_of
    from warp_cloth.envs.rewards import covered_area
    from warp_cloth.envs.scoring import WorldScores
    from warp_cloth.envs.tasks import Task
    from warp_cloth.materials import PRESETS
    from warp_cloth.tasks import coverage

    cloth = build("towel", FORTY_BY_FORTY["width"], FORTY_BY_FORTY["height"], FORTY_BY_FORTY["spacing"],
                  PRESETS["cotton"])
    radius = spacing_of(cloth)
    flat = cloth.positions.astype(np.float64)
    print(f"\nClothFlatten's measures (covered_area + coverage), {cloth.particle_count}-particle towel, crumpled")
    print(f"{'worlds':>8} {'kernels ms':>11} {'spread':>7} {'us/world':>9} {'numpy ms/world':>15} {'x numpy':>9} "
          f"{'equal':>6}")
    for count in args.envs:
        rng = np.random.default_rng(count)
        states = np.stack([crumpled(flat, rng) for _ in range(count)])
        sim = wc.Simulator([Task.scene(cloth)] * count, device=args.device, integrator="xpbd", dt=1.0 / 240.0)
        sim.state.x.assign(states.reshape(-1, 3).astype(np.float32))
        scorer = WorldScores(sim, [cloth] * count, radii=[radius] * count)
        got = scorer.scores()  # warm: kernels loaded
        times = []
        for _ in range(max(args.repeats, 3)):
            wp.synchronize_device(sim.device)
            start = time.perf_counter()
            scorer.scores()
            wp.synchronize_device(sim.device)
            times.append(time.perf_counter() - start)
        kernels, spread = summary(times)
        x = sim.positions().astype(np.float64).reshape(count, -1, 3)
        sample = min(count, args.scoring_numpy)
        start = time.perf_counter()
        want = [(covered_area(x[w], radius), coverage(cloth, x[w])) for w in range(sample)]
        numpy_per_world = (time.perf_counter() - start) / sample
        equal = all(got["covered_area"][w] == a and got["coverage"][w] == c for w, (a, c) in enumerate(want))
        ratio = numpy_per_world * count / kernels
        print(f"{count:8d} {1e3 * kernels:11.2f} {100 * spread:6.0f}% {1e6 * kernels / count:9.1f} "
              f"{1e3 * numpy_per_world:15.2f} {ratio:9.1f} {'yes' if equal else 'NO':>6}", flush=True)
        rows.append({"scoring": "ClothFlatten", "particles": cloth.particle_count, "worlds": count,
                     "kernels_s": round(kernels, 6), "spread": round(spread, 3), "numpy_s_per_world":
                     round(numpy_per_world, 6), "x_numpy": round(ratio, 2), "equal": equal,
                     "host_worlds": scorer.host_worlds})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="ClothFold", help="the sweep's task (goal 2 is ClothFlatten's)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--loop", type=int, default=4, help="one-world environments in the peer loop")
    parser.add_argument("--action", default="picker", choices=["picker", "gripper"])
    parser.add_argument("--width", type=float, default=FORTY["width"])
    parser.add_argument("--height", type=float, default=FORTY["height"])
    parser.add_argument("--spacing", type=float, default=FORTY["spacing"])
    parser.add_argument("--self-collision", default="both", choices=["off", "on", "both"])
    parser.add_argument("--goals", action="store_true", help="also measure the issue's two goals (ratios)")
    parser.add_argument("--goal-envs", type=int, default=512, help="worlds for goal 2 (the goal: 512)")
    parser.add_argument("--goal-steps", type=int, default=2, help="steps per repeat of the goals' runs")
    parser.add_argument("--no-sweep", action="store_true", help="only the goals (with --goals)")
    parser.add_argument("--scoring", action="store_true",
                        help="also time ClothFlatten's measures alone at each --envs: kernels against numpy per world")
    parser.add_argument("--scoring-numpy", type=int, default=8, help="worlds the numpy peer of --scoring is timed on")
    parser.add_argument("--out", default=None, help="write envs_throughput.csv/.json here")
    args = parser.parse_args()
    machine = describe_machine(args.device)
    print(f"device {machine['device_name']} ({machine['device']}), warp {machine['warp']}, {machine['cpu_count']} CPUs")
    cloth = {"width": args.width, "height": args.height, "spacing": args.spacing}
    rows: list = []
    for self_collision in [] if args.no_sweep else {"off": [False], "on": [True], "both": [False, True]}[
            args.self_collision]:
        sweep(args, args.task, cloth, self_collision, rows)
    if args.scoring:
        scoring(args, rows)
    if args.goals:
        goals(args, rows)
    if args.out:
        meta = {**machine, "softgym_fps_quoted": SOFTGYM_FPS, "picker_frames": PICKER_FRAMES}
        name = "envs_throughput" if not args.no_sweep else "envs_goals" if args.goals else "envs_scoring"
        write_results(args.out, name, rows, meta)


if __name__ == "__main__":
    main()
