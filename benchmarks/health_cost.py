"""What the per-frame health check costs: frame time of ``Simulator.run`` with and without it.

    python benchmarks/health_cost.py --device cpu --n 32 --repeats 7
    python benchmarks/health_cost.py --device cuda --n 32 --repeats 7 --worlds 1 64

Runs the same hang (an n x n Table I cloth pinned at two corners, 1 ms steps, 30 fps) alternately with
health on and with the monitor's frame and begin replaced by no-ops, and prints the median and spread
(min..max) of the wall time per frame and the overhead of the median. The budget is 5 % of a frame.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # run from a checkout too
import warp_cloth as wc

__all__ = ["frame_times", "main"]


def _simulator(n: int, worlds: int, device: str):
    scenes = []
    for _ in range(worlds):
        scene = wc.Scene(wc.Cloth.grid(nx=n, ny=n, spacing=0.5 / (n - 1), origin=(0.0, 0.0, 1.0)))
        scene.pin([0, n - 1])
        scenes.append(scene)
    return wc.Simulator(scenes if worlds > 1 else scenes[0], device=device)


def frame_times(n: int, worlds: int, device: str, repeats: int, duration: float) -> dict:
    """Seconds per frame, ``repeats`` runs each, with health on ("on") and off ("off"), interleaved."""
    out = {"on": [], "off": []}
    sim_on, sim_off = _simulator(n, worlds, device), _simulator(n, worlds, device)
    sim_off.health.begin = sim_off.health.finish = lambda: None
    sim_off.health.frame = lambda: None
    sim_off.health.report = lambda world: {}
    for sim in (sim_on, sim_off):  # warm up: compile, record plans, capture graphs
        sim.run(2.0 / 30.0, 30.0)
    for _ in range(repeats):
        for key, sim in (("on", sim_on), ("off", sim_off)):
            start = time.perf_counter()
            result = sim.run(duration, 30.0)
            out[key].append((time.perf_counter() - start) / result.frames)
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--n", type=int, default=32)
    parser.add_argument("--worlds", type=int, nargs="+", default=[1])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--duration", type=float, default=0.5)
    args = parser.parse_args(argv)
    for worlds in args.worlds:
        times = frame_times(args.n, worlds, args.device, args.repeats, args.duration)
        on, off = statistics.median(times["on"]), statistics.median(times["off"])
        print(f"{args.device} {args.n}x{args.n} x {worlds} worlds: frame with health {1e3 * on:.3f} ms "
              f"({1e3 * min(times['on']):.3f}..{1e3 * max(times['on']):.3f}), without {1e3 * off:.3f} ms "
              f"({1e3 * min(times['off']):.3f}..{1e3 * max(times['off']):.3f}); overhead {100 * (on / off - 1):+.1f} %")


if __name__ == "__main__":
    main()
