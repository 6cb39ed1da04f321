"""Picture of the seed hanging experiment: the cloth at a few times, seen from the front and the side.

    python benchmarks/plot_hang.py --out benchmarks/figures/hang.png

Needs matplotlib (``pip install "warp-cloth[plots]"``).
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import warp as wp

import warp_cloth as wc
from warp_cloth._atomic import atomic_path
from warp_cloth.experiments import seed_hanging_scene


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="benchmarks/figures/hang.png")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    wp.config.quiet = True
    times = [0.0, 0.25, 0.5, 1.0, 4.0]
    runs = {}
    for label, tau in (("strain limit 0.1", 0.1), ("no strain limit", None)):
        sim = wc.Simulator(seed_hanging_scene(), dt=1e-3, strain_limit=tau, device=args.device)
        frames, now = [], 0.0
        for t in times:
            sim.step(round((t - now) / sim.dt))
            now = t
            frames.append(sim.positions())
        runs[label] = (frames, sim.metrics())
    faces = seed_hanging_scene().cloth.faces
    figure, axes = plt.subplots(1, 2, figsize=(10, 5), sharey=True)
    for axis, (label, (frames, metrics)) in zip(axes, runs.items(), strict=True):
        for t, x, alpha in zip(times, frames, [0.25, 0.4, 0.55, 0.7, 1.0], strict=True):
            for quad in faces:
                loop = [*quad, quad[0]]
                axis.plot(x[loop, 0], x[loop, 2], color="tab:blue" if t == times[-1] else "grey",
                          alpha=alpha, linewidth=0.8)
        axis.axhline(0.0, color="saddlebrown", linewidth=2)
        axis.plot([0], [1.0], "ro")
        axis.set_title(f"{label}: max strain {metrics['max_strain']:.2f} at t = {times[-1]:g} s")
        axis.set_xlabel("x [m]")
        axis.set_aspect("equal")
    axes[0].set_ylabel("z [m]")
    figure.suptitle("Table I cloth (10 x 5, 80 mm) hung by one corner: t = 0, 0.25, 0.5, 1 s (grey), 4 s (blue)")
    figure.tight_layout()
    with atomic_path(args.out) as temporary:
        figure.savefig(temporary, dpi=80, format="png")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
