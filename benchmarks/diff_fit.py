"""Fit a swung cloth's structural stiffness and density together with ``wc.diff.fit``, from 3x off.

    python benchmarks/diff_fit.py --iterations 150

The observation: a 5 x 4 cloth (Table I-like, air damping 0.3) hung by its top corners and swung
sideways at 0.8 m/s, its positions at 6 times over 0.3 s from a normal Simulator run (2 ms steps).
The fit starts at 3x the true k_structural and density and runs Adam on their logarithms; printed:
each parameter's relative error every ``--every`` iterations, the final errors and the wall time.
Stiffness and density are separable only through air drag (every other force scales with 1/mass).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # run from a checkout too
import warp as wp

import warp_cloth as wc

__all__ = ["main"]

TRUTH = wc.Material(density=0.2, k_structural=0.4, k_shear=0.05, k_bending=0.01, d_structural=0.01, d_shear=0.002,
                    d_bending=0.0005, air_damping=0.3)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=150)
    parser.add_argument("--learning-rate", type=float, default=0.05)
    parser.add_argument("--every", type=int, default=25)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    cloth = wc.Cloth.grid(nx=5, ny=4, spacing=0.05, material=TRUTH, origin=(0.0, 0.0, 0.5), plane="xz")
    scene = wc.Scene(cloth)
    scene.pin(["top_left", "top_right"])
    dt, times = 2e-3, [0.05 * k for k in range(1, 7)]
    swing = np.tile([0.0, 0.8, 0.0], (cloth.particle_count, 1))
    sim = wc.Simulator(scene, dt=dt, device=args.device)
    sim.set_velocities(swing)
    seen = []
    for t in times:
        sim.step(round(t / dt) - sim.steps)
        seen.append(sim.positions())
    start = time.perf_counter()
    result = wc.diff.fit(scene, wc.diff.PositionLoss(np.stack(seen), times=times),
                         {"k_structural": 3.0 * TRUTH.k_structural, "density": 3.0 * TRUTH.density},
                         duration=times[-1], dt=dt, iterations=args.iterations, learning_rate=args.learning_rate,
                         initial_velocities=swing, device=args.device)
    wall = time.perf_counter() - start
    print(f"Warp {wp.config.version}, {wp.get_device(args.device).name}, {time.strftime('%Y-%m-%d %H:%M')}")
    for i in range(0, len(result.history), args.every):
        loss, values = result.history[i]
        errors = "  ".join(f"{name} {100 * (values[name][0] / getattr(TRUTH, name) - 1):+8.3f} %" for name in values)
        print(f"  iteration {i:4d}  loss {loss[0]:.3e} m^2  {errors}")
    errors = {name: 100 * (value / getattr(TRUTH, name) - 1) for name, value in result.values.items()}
    print("final: " + ", ".join(f"{name} {error:+.3f} %" for name, error in errors.items())
          + f"; {args.iterations} iterations x {round(times[-1] / dt)} steps in {wall:.1f} s")


if __name__ == "__main__":
    main()
