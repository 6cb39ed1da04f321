r"""Hashes of the final positions and velocities of CPU runs over scenes, to compare two trees bit for bit.

Scenes: the peers' paper (10 x 5) and towel (30 x 30) hung (strain limit on and off, self-collision off
and on) and dropped on the box; a flat cloth in wind on the ground (lattice and CSR springs, two worlds);
two hung corners driven together and a kicked cloth (self-contact with rebuilds); a sphere swept through
the hung towel by ``Simulator.run``. Run it from each tree's benchmarks/ (copy it into an older one: the
benchmarks import the package of the tree they sit in) and compare the lines (" [fused]" marks a run on
the fused CPU steps):

    python /tree/a/benchmarks/bitwise_hashes.py > a.txt
    python /tree/b/benchmarks/bitwise_hashes.py > b.txt && diff <(sed 's/ \[fused\]//' a.txt) b.txt

Options: ``--fused auto|on|off`` (fused_steps; not passed: the tree's default), ``--steps`` per scene,
``--chunk`` steps per ``sim.step`` call, ``--only`` a substring of the scene labels.
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np
import warp as wp
from peers_models import Ours, cloth_spec

import warp_cloth as wc

__all__ = ["scenes"]


def _digest(sim) -> str:
    return hashlib.sha256(sim.positions().tobytes() + sim.velocities().tobytes()).hexdigest()[:16]


def _sweep(t):
    pose = np.eye(4)
    pose[:3, 3] = (0.0, -0.2 + 0.8 * t, 0.55)
    return pose


def _squeezer(pins):
    def squeeze(sim):
        sim.set_pin_velocity([pins[0]], (0.4, 0.0, 0.0))
        sim.set_pin_velocity([pins[1]], (-0.4, 0.0, 0.0))
    return squeeze


def _kick(sim):
    sim.set_velocities(np.random.default_rng(3).normal(0.0, 1.0, (sim.model.particle_count, 3)))


def scenes():
    """(label, make(options) -> Simulator, setup(sim) or None, run frame by frame)."""
    out = []
    for name in ("paper", "towel"):
        for tau in (0.1, None):
            for self_collision in (False, True):
                spec = cloth_spec(name, "hang", self_collision)
                scene = wc.Scene(spec.cloth()).pin(spec.pinned())
                out.append((f"{name} hang tau={tau} self={self_collision}",
                            lambda o, s=scene, t=tau, c=self_collision: wc.Simulator(
                                s, dt=1e-3, device="cpu", strain_limit=t, self_collision=c, **o), None, False))
    flat = wc.Cloth.grid(nx=12, ny=9, spacing=0.03, origin=(0.0, 0.0, 0.05))
    windy = wc.Scene(flat, wind=(0.5, 0.0, 0.0))
    for self_collision in (False, True):
        for kernel in ("lattice", "csr"):
            out.append((f"drop 12x9 {kernel} self={self_collision}", lambda o, c=self_collision, k=kernel: wc.Simulator(
                [windy, windy], dt=1e-3, device="cpu", self_collision=c, spring_kernel=k, collision_thickness=0.01,
                **o), None, False))
    spec = cloth_spec("14x10@0.03", "hang", True)
    for self_collision in (False, True):
        for tau in (0.1, None):
            scene = wc.Scene(spec.cloth()).pin(spec.pinned())
            out.append((f"squeeze 14x10 tau={tau} self={self_collision}", lambda o, s=scene, t=tau, c=self_collision:
                        wc.Simulator(s, dt=1e-3, device="cpu", self_collision=c, strain_limit=t, **o),
                        _squeezer(spec.pinned()), False))
    for self_collision in (False, True):
        out.append((f"crumple 12x9 self={self_collision}", lambda o, c=self_collision: wc.Simulator(
            wc.Scene(flat), dt=1e-3, device="cpu", self_collision=c, collision_thickness=0.01, **o), _kick, False))
    for name in ("paper", "towel"):
        for self_collision in (False, True):
            out.append((f"boxdrop {name} self={self_collision}", lambda o, n=name, c=self_collision: Ours(
                cloth_spec(n, "drop", c), 1, "cpu", **({"fused": o["fused_steps"]} if o else {})).sim, None, False))
    for self_collision in (False, True):
        spec = cloth_spec("towel", "hang", self_collision)
        scene = wc.Scene(spec.cloth()).pin(spec.pinned())
        scene.add_collider(wc.colliders.Sphere(center=(0, 0, 0), radius=0.06, trajectory=_sweep))
        out.append((f"sphere towel self={self_collision}", lambda o, s=scene, c=self_collision: wc.Simulator(
            s, dt=1e-3, device="cpu", self_collision=c, **o), None, True))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fused", choices=["auto", "on", "off"], default=None)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--chunk", type=int, default=30)
    parser.add_argument("--only", default="")
    args = parser.parse_args()
    wp.config.quiet = True
    options = {} if args.fused is None else {"fused_steps": {"auto": None, "on": True, "off": False}[args.fused]}
    for label, make, setup, by_frames in scenes():
        if args.only not in label:
            continue
        sim = make(options)
        if setup is not None:
            setup(sim)
        if by_frames:
            sim.run(args.steps * 1e-3, fps=30.0)
        else:
            for start in range(0, args.steps, args.chunk):
                sim.step(min(args.chunk, args.steps - start))
        fused = " [fused]" if getattr(sim.solver, "fused", None) is not None else ""
        print(f"{label}: {_digest(sim)}{fused}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
