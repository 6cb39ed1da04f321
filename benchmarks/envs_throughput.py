"""Environment steps per second of wc.envs against the number of worlds, beside a loop over one-world envs.

    python benchmarks/envs_throughput.py --device cpu --envs 1 4 16 --steps 3
    python benchmarks/envs_throughput.py --device cuda:0 --envs 1 64 512 4096 --loop 64

Each size: ``make(task, N, action="picker")``, one warm-up step, then ``--steps`` steps of random
actions, repeated ``--repeats`` times (the spread is printed). The peer, measured in the same run:
``--loop`` separate one-world environments stepped one after another. An env step is one picker
action (PICKER_FRAMES frames of FRAME_TIME, the Simulator's substeps in each). SoftGym's figure
for comparison is quoted from issue 20 (55 frames/s for a 40-particle cloth on an RTX 3080, not
measured here).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

import warp_cloth as wc


def steps_per_second(env, steps: int, repeats: int) -> list:
    env.reset(seed=0)
    env.action_space.seed(0)
    env.step(env.action_space.sample())  # warm: kernels loaded, graphs captured
    rates = []
    for _ in range(repeats):
        actions = [env.action_space.sample() for _ in range(steps)]
        start = time.perf_counter()
        for action in actions:
            env.step(action)
        wp.synchronize_device(env.sim.device)
        rates.append(env.num_envs * steps / (time.perf_counter() - start))
    return rates


def loop_steps_per_second(task: str, count: int, device, steps: int, options: dict) -> float:
    envs = [wc.envs.make(task, 1, device=device, **options) for _ in range(count)]
    for env in envs:
        env.reset(seed=0)
        env.action_space.seed(0)
        env.step(env.action_space.sample())
    start = time.perf_counter()
    for _ in range(steps):
        for env in envs:
            env.step(env.action_space.sample())
    wp.synchronize_device(envs[0].sim.device)
    return count * steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="ClothFold")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--loop", type=int, default=4, help="one-world environments in the peer loop")
    parser.add_argument("--width", type=float, default=0.3)
    parser.add_argument("--spacing", type=float, default=0.03)
    parser.add_argument("--self-collision", action="store_true")
    args = parser.parse_args()
    options = {"width": args.width, "height": args.width, "spacing": args.spacing,
               "sim_options": {"self_collision": args.self_collision}}
    probe = wc.envs.make(args.task, 1, device=args.device, **options)
    probe.reset(seed=0)
    print(f"{args.task}, {probe.sim.world_particles} particles a world, device {probe.sim.device}, warp "
          f"{wp.config.version}, self-collision {'on' if args.self_collision else 'off'}")
    loop = loop_steps_per_second(args.task, args.loop, args.device, args.steps, options)
    print(f"peer: loop over {args.loop} one-world envs: {loop:10.1f} env steps/s")
    print(f"{'worlds':>8} {'env steps/s':>12} {'spread':>8} {'x loop':>8}")
    for count in args.envs:
        env = wc.envs.make(args.task, count, device=args.device, **options)
        rates = steps_per_second(env, args.steps, args.repeats)
        median = float(np.median(rates))
        spread = (max(rates) - min(rates)) / median
        print(f"{count:8d} {median:12.1f} {100 * spread:7.1f}% {median / loop:8.2f}")
        env.close()


if __name__ == "__main__":
    main()
