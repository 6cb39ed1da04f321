"""What the per-frame health check costs: frame time of ``Simulator.run`` with and without it.

    python benchmarks/health_cost.py --device cpu --n 32 --repeats 7
    python benchmarks/health_cost.py --device cuda --n 32 --repeats 7 --worlds 1 64

Runs the same hang (an n x n cloth of the default material pinned at two corners, 1 ms steps, 30 fps)
alternately with health on and with the monitor's begin, frame and finish replaced by no-ops, after
one untimed run of each (kernels compiled, plans recorded, CUDA graphs captured). Each repeat times one
run with health and one without, back to back; the overhead of a repeat is their ratio. It prints the
machine (device, Warp, load average), the median and spread (min..max) of the wall time per frame
with and without health, the overhead's median and spread over the repeats, and whether the median
is within the budget: 5 % of a frame. ``--json DIR`` writes the rows as CSV and JSON there too.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # run from a checkout too
sys.path.insert(0, os.path.dirname(__file__))
import warp as wp
from common import describe_machine, write_results

import warp_cloth as wc

BUDGET = 0.05  # the health check may cost at most this fraction of a frame

__all__ = ["BUDGET", "frame_times", "main", "summary"]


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
    for sim in (sim_on, sim_off):  # warm up: compile, record plans, capture every frame's graph
        sim.run(duration, 30.0)
    for _ in range(repeats):
        for key, sim in (("on", sim_on), ("off", sim_off)):
            wp.synchronize_device(sim.device)
            start = time.perf_counter()
            result = sim.run(duration, 30.0)  # ends with a device synchronisation
            out[key].append((time.perf_counter() - start) / result.frames)
    return out


def summary(times: dict) -> dict:
    """Medians and spreads [s per frame] and the overhead (on / off - 1) of each repeat's pair."""
    overhead = [on / off - 1.0 for on, off in zip(times["on"], times["off"], strict=True)]
    return {"on": statistics.median(times["on"]), "on_min": min(times["on"]), "on_max": max(times["on"]),
            "off": statistics.median(times["off"]), "off_min": min(times["off"]), "off_max": max(times["off"]),
            "overhead": statistics.median(overhead), "overhead_min": min(overhead), "overhead_max": max(overhead)}


def main(argv=None) -> list:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--n", type=int, default=32)
    parser.add_argument("--worlds", type=int, nargs="+", default=[1])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--duration", type=float, default=0.5, help="simulated seconds per timed run")
    parser.add_argument("--json", metavar="DIR", help="also write health_cost.csv and .json there")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.n < 2 or args.duration < 1.0 / 30.0 or min(args.worlds) < 1:
        parser.error("--repeats >= 1, --n >= 2, --duration >= one frame (1/30 s) and --worlds >= 1")
    machine = {**describe_machine(args.device), "load_average": os.getloadavg()[0]}
    print(f"{machine['device_name']} ({machine['device']}), Warp {machine['warp']}, load average "
          f"{machine['load_average']:.2f} on {machine['cpu_count']} CPUs; {args.repeats} repeats of "
          f"{args.duration:g} s")
    rows = []
    for worlds in args.worlds:
        s = summary(frame_times(args.n, worlds, args.device, args.repeats, args.duration))
        verdict = "within" if s["overhead"] <= BUDGET else "over"
        print(f"{args.device} {args.n}x{args.n} x {worlds} worlds: frame with health {1e3 * s['on']:.3f} ms "
              f"({1e3 * s['on_min']:.3f}..{1e3 * s['on_max']:.3f}), without {1e3 * s['off']:.3f} ms "
              f"({1e3 * s['off_min']:.3f}..{1e3 * s['off_max']:.3f}); overhead {100 * s['overhead']:+.1f} % "
              f"({100 * s['overhead_min']:+.1f}..{100 * s['overhead_max']:+.1f} %), {verdict} the "
              f"{100 * BUDGET:g} % budget", flush=True)
        rows.append({"device": args.device, "n": args.n, "worlds": worlds, **s})
    if args.json:
        write_results(args.json, "health_cost", rows, {**machine, "repeats": args.repeats,
                                                       "duration_s": args.duration})
    return rows


if __name__ == "__main__":
    main()
