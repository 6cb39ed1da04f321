"""Speed regression between two source trees: the same scenes, the same public API, in one call.

Measures the figures a refactor must not slow down (issue 16): one large cloth's substep
throughput (Warp's benchmark lattice, as ``step_throughput.py``, no strain limiting), the paper's
cloth batched over many worlds (as ``batch_throughput.py``, strain limiting off and on), and the
cost of self-collision with triangles on a dropped sheet (as ``collision_cost.py``: the ratio to
the bare step of the same sheet). Only the public API both trees share is used, so one script
times both; ``--tree`` names the checkout whose ``warp_cloth`` is imported.

Run it several times alternating the trees (``benchmarks/regression.sh`` does) and compare
medians; each run prints ``regression.<figure>.<metric> value`` lines and a JSON line.

    python benchmarks/regression.py --tree . --device cpu --step-sizes 64 --worlds 64 --collision-sizes 32
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time

FPS, SUBSTEPS = 60.0, 16
K, KD, MASS, SPACING = 1000.0, 10.0, 0.1, 0.1


def timed(function, repeats: int, wp, device) -> tuple:
    """(median wall seconds, spread in % of the median: max - min) of ``function()`` over ``repeats`` runs."""
    times = []
    for _ in range(repeats):
        wp.synchronize_device(device)
        start = time.perf_counter()
        function()
        wp.synchronize_device(device)
        times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return median, 100.0 * (max(times) - min(times)) / median


def large_cloth(wc, dim: int, device, frames: int, repeats: int, wp) -> dict:
    material = wc.Material(density=1.0, k_structural=K, k_shear=K, k_bending=K, d_structural=KD,
                           d_shear=KD, d_bending=KD, air_damping=0.0, thickness=0.01)
    cloth = wc.Cloth.grid(nx=dim, ny=dim, spacing=SPACING, material=material, plane="xz", particle_mass=MASS)
    scene = wc.Scene(cloth, gravity=(0.0, -9.81, 0.0)).pin([0, dim - 1])
    sim = wc.Simulator(scene, dt=1.0 / FPS / SUBSTEPS, strain_limit=None, device=device)
    sim.step(SUBSTEPS)  # compile, capture

    def run():
        for _ in range(frames):
            sim.step(SUBSTEPS)

    median, spread = timed(run, repeats, wp, device)
    work = dim * dim * SUBSTEPS * frames
    return {"G_particle_substeps_per_s": work / median / 1e9, "spread_pct": spread}


def batched_paper_cloth(wc, worlds: int, strain_limit, device, substeps: int, repeats: int, wp) -> dict:
    cloth = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, material=wc.materials.SEED_TABLE_I, origin=(0, 0, 1.0),
                          plane="xz")
    scenes = [wc.Scene(cloth, ground=True).pin([0]) for _ in range(worlds)]
    sim = wc.Simulator(scenes, dt=1.0e-3, strain_limit=strain_limit, device=device)
    sim.step(substeps)
    median, spread = timed(lambda: sim.step(substeps), repeats, wp, device)
    return {"G_particle_steps_per_s": 50 * worlds * substeps / median / 1e9, "spread_pct": spread}


def self_collision_cost(wc, dim: int, device, substeps: int, repeats: int, wp) -> dict:
    spacing = 1.0 / (dim - 1)
    material = dataclasses.replace(wc.materials.SEED_TABLE_I, thickness=min(0.002, 0.5 * spacing))
    rows, spreads = {}, []
    for name, options in (("bare", {}), ("self_triangles", {"self_collision": True})):
        cloth = wc.Cloth.grid(nx=dim, ny=dim, spacing=spacing, material=material, origin=(-0.5, -0.5, 1.203),
                              plane="xy")
        ball = wc.colliders.Sphere(center=(0.0, 0.0, 0.95), radius=0.25)
        # The ball is in both runs (the bare step of collision_cost has none: its collider pass is
        # cheap next to self-collision, and here both configurations need the same fall).
        sim = wc.Simulator(wc.Scene(cloth, colliders=[ball]), dt="auto", device=device, **options)
        for _ in range(min(300, max(1, round(0.03 / sim.dt / substeps)))):
            sim.step(substeps)
        sim.check()
        median, spread = timed(lambda sim=sim: sim.step(substeps), repeats, wp, device)
        rows[name] = median / substeps
        spreads.append(spread)
    return {"bare_us": rows["bare"] * 1e6, "self_triangles_us": rows["self_triangles"] * 1e6,
            "ratio": rows["self_triangles"] / rows["bare"], "spread_pct": max(spreads)}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tree", default=os.path.join(os.path.dirname(__file__), ".."),
                        help="the checkout whose warp_cloth is timed")
    parser.add_argument("--label", default=None, help="name printed with every figure (default: the tree)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--step-sizes", type=int, nargs="*", default=[1024, 2048])
    parser.add_argument("--worlds", type=int, nargs="*", default=[8192])
    parser.add_argument("--collision-sizes", type=int, nargs="*", default=[256])
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    sys.path.insert(0, os.path.abspath(args.tree))
    import warp as wp

    wp.config.quiet = True
    wp.init()
    import warp_cloth as wc

    label = args.label or os.path.basename(os.path.abspath(args.tree))
    device = wp.get_device(args.device)
    figures = {"label": label, "tree": os.path.dirname(wc.__file__), "device": device.name, "warp": wp.config.version}

    def report(name, values):
        figures[name] = values
        for metric, value in values.items():
            print(f"regression.{label}.{name}.{metric} {value}", flush=True)

    for dim in args.step_sizes:
        report(f"step_{dim}", large_cloth(wc, dim, device, args.frames, args.repeats, wp))
    for worlds in args.worlds:
        for strain_limit in (None, 0.1):
            report(f"batch_{worlds}_sl{strain_limit}",
                   batched_paper_cloth(wc, worlds, strain_limit, device, 33, args.repeats, wp))
    for dim in args.collision_sizes:
        report(f"collision_{dim}", self_collision_cost(wc, dim, device, 10, args.repeats, wp))
    print("JSON " + json.dumps(figures), flush=True)


if __name__ == "__main__":
    main()
