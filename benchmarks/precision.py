"""Single against double precision: the paper's hanging cloth in float32 (the Simulator) and float64.

The float64 run is ``tests/reference64.py``, a numpy twin of the symplectic-Euler step (springs,
drag, gravity, pins, ground, colour-by-colour Provot sweeps). Prints the max and RMS distance
between the two over time; both start from the same positions.

    python benchmarks/precision.py --duration 4
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
from common import describe_machine, emit, write_results

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from reference64 import DoublePrecisionReference

import warp_cloth as wc
from warp_cloth.experiments import seed_hanging_scene


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=4.0)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--every", type=int, default=100, help="report every this many steps")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args()
    scene = seed_hanging_scene()
    sim = wc.Simulator(scene, dt=args.dt, strain_limit=0.1, device="cpu")
    reference = DoublePrecisionReference(sim.model, scene.cloth.positions, dt=args.dt, strain_limit=0.1,
                                         iterations=sim.solver.strain_limit_iterations)
    rows = []
    for step in range(1, round(args.duration / args.dt) + 1):
        sim.step(1)
        reference.step()
        if step % args.every == 0:
            distance = np.linalg.norm(sim.positions().astype(np.float64) - reference.x, axis=1)
            rows.append({"t_s": round(step * args.dt, 6), "max_m": float(distance.max()),
                         "rms_m": float(np.sqrt((distance**2).mean()))})
            emit(f"precision.t{rows[-1]['t_s']:g}", "max_mm", f"{rows[-1]['max_m'] * 1e3:.4f}")
    write_results(args.out, "precision", rows, describe_machine("cpu"))
    peak = max(rows, key=lambda r: r["max_m"])
    print(f"float32 against float64: peak {peak['max_m'] * 1e3:.3f} mm at t = {peak['t_s']} s, "
          f"{rows[-1]['max_m'] * 1e3:.3f} mm (RMS {rows[-1]['rms_m'] * 1e3:.3f} mm) at the end")


if __name__ == "__main__":
    main()
