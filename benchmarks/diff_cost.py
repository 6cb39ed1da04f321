"""What a gradient costs: ``wc.diff.value_and_grad`` against the Simulator's forward run, and its memory.

    python benchmarks/diff_cost.py --device cpu --case paper --repeats 3
    python benchmarks/diff_cost.py --device cuda --case paper large --repeats 3

Cases: ``paper`` (the seed paper's 10 x 5 cloth at 80 mm, hung by a corner, 2 s at 1 ms) and ``large``
(a 128 x 128 Table I cloth at 20 mm hung by two corners, 1 s at 1 ms; ``--duration`` shortens a case). For each:
the Simulator's forward run (the peer, same physics, same steps), ``value_and_grad`` (a taped forward
plus the backward pass) without and with ``checkpoint_every = round(sqrt(steps))``, each the median
(min..max) of ``--repeats`` runs and its ratio to the forward run; the tape's bytes per step and peak
from ``memory_estimate`` (on the CPU its ``cpu_fused`` figures: one forward and one reverse launch),
and on CUDA the memory pool's measured high-water mark of each run.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # run from a checkout too
import warp as wp

import warp_cloth as wc
from warp_cloth.experiments import seed_hanging_scene

__all__ = ["main", "measure"]


def _case(name: str):
    """(scene, duration [s])."""
    if name == "paper":
        return seed_hanging_scene(), 2.0
    n = 128
    # 2 cm spacing keeps Table I stable at 1 ms (at 4 mm its damping would need 37 us steps).
    cloth = wc.Cloth.grid(nx=n, ny=n, spacing=0.02, material=wc.materials.SEED_TABLE_I,
                          origin=(0.0, 0.0, 3.0), plane="xz")
    scene = wc.Scene(cloth, ground=True)
    scene.pin([0, n - 1])
    return scene, 1.0


def _timed(call, device) -> float:
    wp.synchronize_device(device)
    start = time.perf_counter()
    call()
    wp.synchronize_device(device)
    return time.perf_counter() - start


def _high_water(call, device):
    """Bytes the CUDA memory pool's high-water mark rose to above the pool's use at the start (None on the CPU).

    The mark never falls, so calls are made smallest peak first (see ``measure``); None when it did not rise.
    """
    device = wp.get_device(device)
    if not device.is_cuda or not wp.is_mempool_enabled(device):
        call()
        return None
    wp.synchronize_device(device)
    before, high_before = wp.get_mempool_used_mem_current(device), wp.get_mempool_used_mem_high(device)
    call()
    wp.synchronize_device(device)
    high = wp.get_mempool_used_mem_high(device)
    return high - before if high > high_before else None


def measure(case: str, device: str, repeats: int, duration: float | None = None) -> dict:
    scene, default_duration = _case(case)
    duration = duration or default_duration
    dt = 1e-3
    steps = round(duration / dt)
    every = max(1, round(math.sqrt(steps)))
    loss = wc.diff.PositionLoss(scene.cloth.positions)
    wrt = ["k_structural", "k_shear", "k_bending", "density", "initial_positions"]
    sim = wc.Simulator(scene, dt=dt, strain_limit=0.1, device=device)

    def forward():
        sim.step(steps)

    def gradient(checkpoint_every):
        return lambda: wc.diff.value_and_grad(scene, loss, wrt, duration=duration, dt=dt, device=device,
                                              checkpoint_every=checkpoint_every)

    # Smallest memory first, so that each run's pool high-water mark is its own.
    runs = {"forward": forward, f"checkpoint_every={every}": gradient(every), "value_and_grad": gradient(None)}
    pool = {key: _high_water(call, device) for key, call in runs.items()}  # warm up: compile, allocate
    times = {key: [] for key in runs}
    for _ in range(repeats):
        for key, call in runs.items():
            times[key].append(_timed(call, device))
    memory = {key: wc.diff.memory_estimate(scene, duration=duration, dt=dt, checkpoint_every=k)
              for key, k in (("value_and_grad", None), (f"checkpoint_every={every}", every))}
    return {"case": case, "steps": steps, "particles": scene.cloth.particle_count, "times": times, "pool": pool,
            "memory": memory, "device": str(wp.get_device(device).alias)}


def _report(result: dict) -> None:
    times = result["times"]
    forward = statistics.median(times["forward"])
    print(f"\n{result['case']}: {result['particles']} particles, {result['steps']} steps of 1 ms")
    for key, values in times.items():
        median = statistics.median(values)
        line = f"  {key:24s} {median:8.3f} s ({min(values):.3f}..{max(values):.3f})  {median / forward:6.2f}x forward"
        if key in result["memory"]:
            m = result["memory"][key]
            fused = m["cpu_fused"]
            if result["device"] == "cpu" and fused is not None:  # the CPU's fused run (diff/fused_run.py)
                line += (f"  CPU fused {fused['bytes_per_step'] / 1e3:.1f} kB/step, "
                         f"peak {fused['peak_bytes'] / 1e6:.1f} MB")
            else:
                line += (f"  tape {m['bytes_per_step'] / 1e3:.1f} kB/step, {m['taped_steps']} taped steps, "
                         f"peak {m['peak_bytes'] / 1e6:.1f} MB")
        if result["pool"].get(key) is not None:
            line += f", pool high-water {result['pool'][key] / 1e6:.1f} MB"
        print(line)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--case", nargs="+", default=["paper"], choices=["paper", "large"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=None, help="seconds simulated (default: the case's)")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    print(f"Warp {wp.config.version}, device {wp.get_device(args.device).name}, {time.strftime('%Y-%m-%d %H:%M')}")
    for case in args.case:
        _report(measure(case, args.device, args.repeats, args.duration))


if __name__ == "__main__":
    main()
