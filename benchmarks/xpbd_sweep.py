"""XPBD over extremes: does any run diverge? (the README's XPBD paragraph)

A 3 x 3 cloth (5 cm lattice, air damping 0.3 kg m^-2 s^-1) hung by a corner, for every decade of
structural stiffness 1e-3..1e6 N/m (shear k/10, bending k/100), particle mass 1e-5..10 kg and
dt 1e-5..0.1 s, damping ratio 0 and 0.05 per spring, with and without strain limiting (tau 0.1):
1400 runs of 1 s or 2000 steps, whichever is shorter. A run counts as unbounded when a position
or velocity is not finite, a particle moves faster than 50 m/s, or one ends 10 m from the origin.

    python benchmarks/xpbd_sweep.py --out bench_out      # about 2 minutes on one CPU core
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
from common import describe_machine, emit, write_results

import warp_cloth as wc


def run(k: float, mass: float, dt: float, tau: float | None, zeta: float, device: str) -> dict:
    d = zeta * 2.0 * np.sqrt(k * mass)  # damping ratio zeta on one spring between two such particles
    material = wc.Material(density=0.2, k_structural=k, k_shear=k / 10, k_bending=k / 100, d_structural=d,
                           d_shear=d / 10, d_bending=d / 100, air_damping=0.3)
    cloth = wc.Cloth.grid(nx=3, ny=3, spacing=0.05, material=material, particle_mass=mass, origin=(0, 0, 1),
                          plane="xz")
    sim = wc.Simulator(wc.Scene(cloth).pin([0]), integrator="xpbd", dt=dt, strain_limit=tau, device=device,
                       on_divergence="freeze")
    sim.step(min(round(1.0 / dt), 2000))
    speed = float(np.abs(sim.velocities()).max())
    reach = float(np.abs(sim.positions()).max())
    bounded = bool(np.isfinite(speed) and np.isfinite(reach) and speed < 50.0 and reach < 10.0)
    return {"k": k, "mass": mass, "dt": dt, "tau": tau, "zeta": zeta, "max_speed": speed, "max_abs_x": reach,
            "bounded": bounded}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args()
    rows = [run(k, mass, dt, tau, zeta, args.device) for k, mass, dt, tau, zeta in itertools.product(
        [10.0**e for e in range(-3, 7)], [10.0**e for e in range(-5, 2)], [1e-5, 1e-4, 1e-3, 1e-2, 1e-1],
        [None, 0.1], [0.0, 0.05])]
    unbounded = [r for r in rows if not r["bounded"]]
    emit("xpbd_sweep", "runs", len(rows))
    emit("xpbd_sweep", "unbounded", len(unbounded))
    emit("xpbd_sweep", "max_speed_bounded", max(r["max_speed"] for r in rows if r["bounded"]))
    for r in unbounded:
        print("unbounded:", r)
    write_results(args.out, "xpbd_sweep", rows, describe_machine(args.device))


if __name__ == "__main__":
    main()
