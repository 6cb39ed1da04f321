"""What a gradient costs: ``wc.diff.value_and_grad`` against its forward run and against Newton's gradient.

    python benchmarks/gradients.py --device cpu --case paper --duration 0.3 --repeats 3
    python benchmarks/gradients.py --device cpu --case lattice --size 32 --duration 0.05 --worlds 4
    python benchmarks/gradients.py --device cuda --case paper lattice --repeats 3
    python benchmarks/gradients.py --device cpu --case paper --duration 0.5 --paired 15

Cases: ``paper`` (the seed paper's 10 x 5 cloth at 80 mm hung by a corner, 2 s at 1 ms) and ``lattice``
(``--size``\u00b2 particles, default 256, 20 mm apart, Table I, hung by two corners, 0.1 s at 1 ms; use a small
``--size`` on the CPU). ``--duration`` overrides the case's run length. For each case, each the median
(min..max) of ``--repeats`` runs:

- ours: the Simulator's forward run (no tape, the peer of the gradient's cost), ``value_and_grad``
  (taped forward + backward, the whole tape) and with ``checkpoint_every = round(sqrt(steps))``, each
  as a multiple of the forward run; with and without strain limiting (Newton has none);
- with ``--paired N``: N gradients (whole tape), each over the mean of the forward runs just before and
  after it, median (min..max), with and without strain limiting; on the CPU in CPU time
  (``time.process_time``: Warp's CPU kernels run in this thread, and what other processes on a shared
  machine take is not counted), so the ratio holds while the machine's speed changes between runs;
- the tape's bytes per step and peak, with and without checkpointing (``wc.diff.memory_estimate``): the
  GPU's taped path, and the CPU's fused run (``cpu_fused``: one forward and one hand-written reverse
  launch; the rows, spring lengths and sweep log of every step kept, or under checkpointing the end States
  only);
- batched gradients: ``--worlds`` copies of the scene in one ``value_and_grad`` (one backward pass),
  worlds per second = W / time;
- the peer: Newton's ``SolverSemiImplicit`` on the same lattice (same particles, masses, pins, springs
  with the same k and d per type; no drag, no strain limit, no ground contact: Newton's semi-implicit
  solver has no strain limiter), one State per step on a ``wp.Tape`` as Newton's diffsim examples do,
  a squared-distance loss at the end, differentiated with respect to every spring's stiffness and the
  initial positions: forward alone, forward + backward, its bytes per step, and W worlds replicated
  in one Model.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # run from a checkout too
import numpy as np
import warp as wp

import warp_cloth as wc
from warp_cloth.experiments import seed_hanging_scene
from warp_cloth.materials import SPRING_TYPES

__all__ = ["main", "measure", "newton_peer", "paired_ratios"]

_TYPE_FIELD = {"structural": "structural", "shear": "shear", "bending": "bending", "stitch": "structural"}
_WRT = ["k_structural", "k_shear", "k_bending", "density", "initial_positions"]


def case_scene(name: str, size: int):
    """(scene, default duration [s])."""
    if name == "paper":
        return seed_hanging_scene(), 2.0
    # 2 cm spacing keeps Table I stable at 1 ms (at 4 mm its damping would need 37 us steps).
    cloth = wc.Cloth.grid(nx=size, ny=size, spacing=0.02, material=wc.materials.SEED_TABLE_I,
                          origin=(0.0, 0.0, 0.02 * size + 1.0), plane="xz")
    scene = wc.Scene(cloth, ground=True)
    scene.pin([0, size - 1])
    return scene, 0.1


def paired_ratios(forward, gradient, device, count: int) -> list:
    """``count`` ratios gradient / mean(forward before, forward after) of back-to-back calls, after a warm-up of
    each; CPU time on the CPU, else wall time."""
    clock = time.process_time if wp.get_device(device).is_cpu else time.perf_counter

    def timed(call) -> float:
        wp.synchronize_device(device)
        start = clock()
        call()
        wp.synchronize_device(device)
        return clock() - start

    forward()
    gradient()
    ratios, before = [], timed(forward)
    for _ in range(count):
        took = timed(gradient)
        after = timed(forward)
        ratios.append(took / (0.5 * (before + after)))
        before = after
    return ratios


def _timed(call, device, repeats: int) -> list:
    """Wall times [s] of ``repeats`` calls after one warm-up call (compile, allocate)."""
    call()
    times = []
    for _ in range(repeats):
        wp.synchronize_device(device)
        start = time.perf_counter()
        call()
        wp.synchronize_device(device)
        times.append(time.perf_counter() - start)
    return times


class NewtonPeer:
    """The scene's lattice as a Newton Model (W copies), stepped by SolverSemiImplicit on a tape."""

    def __init__(self, scene, steps: int, dt: float, device, worlds: int = 1):
        import newton

        cloth = scene.cloth
        model = wc.Model.from_scene(scene, "cpu")
        kinds = np.repeat(np.arange(len(SPRING_TYPES)), model.spring_type_counts)
        material = cloth.material
        ke = np.array([material.stiffness(_TYPE_FIELD[t]) for t in SPRING_TYPES])[kinds]
        kd = np.array([material.damping(_TYPE_FIELD[t]) for t in SPRING_TYPES])[kinds]
        pairs = model.spring_indices.numpy()
        masses = cloth.masses.astype(float).copy()
        masses[list(scene.pinned)] = 0.0
        builder = newton.ModelBuilder(gravity=(0.0, 0.0, -9.81))
        n = cloth.particle_count
        for w in range(worlds):
            offset = np.array([3.0 * w * (np.ptp(cloth.positions[:, 0]) + 1.0), 0.0, 0.0])
            builder.add_particles([tuple(p) for p in cloth.positions + offset], [(0.0, 0.0, 0.0)] * n,
                                  masses.tolist(), radius=[1e-3] * n)
            for (i, j), k, d in zip(pairs, ke, kd, strict=True):
                builder.add_spring(int(i) + w * n, int(j) + w * n, float(k), float(d), 0.0)
        self.model = builder.finalize(device=device, requires_grad=True)
        self.model.particle_grid = None  # no particle-particle contact (its warning: it corrupts gradients)
        self.solver = newton.solvers.SolverSemiImplicit(self.model, enable_tri_contact=False)
        self.states = [self.model.state(requires_grad=True) for _ in range(steps + 1)]
        self.control = self.model.control()
        self.target = wp.array(np.tile(cloth.positions, (worlds, 1)), dtype=wp.vec3, device=device)
        self.loss = wp.zeros(1, dtype=float, device=device, requires_grad=True)
        self.steps, self.dt, self.device = steps, dt, device

    def forward(self) -> None:
        for t in range(self.steps):
            self.states[t].clear_forces()
            self.solver.step(self.states[t], self.states[t + 1], self.control, None, self.dt)
        self.loss.zero_()
        wp.launch(_squared_distance, self.model.particle_count, [self.states[-1].particle_q, self.target,
                  1.0 / self.model.particle_count], [self.loss], device=self.device)

    def gradient(self) -> None:
        tape = wp.Tape()
        with tape:
            self.forward()
        tape.backward(self.loss)
        # copies: on the CPU .numpy() shares the memory that tape.zero() clears
        self.gradients = (np.array(self.model.spring_stiffness.grad.numpy()),
                          np.array(self.states[0].particle_q.grad.numpy()))
        tape.zero()

    def bytes_per_step(self) -> int:
        """One State's arrays with their gradients (what its tape keeps per step)."""
        state = self.states[1]
        arrays = [a for a in vars(state).values() if isinstance(a, wp.array)]
        return sum(a.capacity * (2 if a.requires_grad else 1) for a in arrays)


@wp.kernel
def _squared_distance(x: wp.array(dtype=wp.vec3), target: wp.array(dtype=wp.vec3), scale: float,
                      loss: wp.array(dtype=float)):
    p = wp.tid()
    wp.atomic_add(loss, 0, wp.length_sq(x[p] - target[p]) * scale)


def newton_peer(scene, steps, dt, device, repeats, worlds) -> dict:
    """Newton's forward and forward + backward times (one world and ``worlds`` worlds), or the reason it failed."""
    try:
        one = NewtonPeer(scene, steps, dt, device)
        out = {"forward": _timed(one.forward, device, repeats), "gradient": _timed(one.gradient, device, repeats),
               "bytes_per_step": one.bytes_per_step()}
        stiffness = one.gradients[0]
        out["finite"] = bool(np.all(np.isfinite(stiffness)) and np.any(stiffness != 0.0))
        batch = NewtonPeer(scene, steps, dt, device, worlds)
        out["batched"] = _timed(batch.gradient, device, repeats)
        return out
    except Exception as error:  # the peer is optional: report why it did not run
        hint = "; pip install '.[peers]' for Newton" if isinstance(error, ImportError) else ""
        return {"error": f"{type(error).__name__}: {error}{hint}"}


def measure(case: str, device: str, repeats: int, duration: float | None, size: int, worlds: int,
            paired: int = 0) -> dict:
    scene, default_duration = case_scene(case, size)
    duration = duration or default_duration
    dt = 1e-3
    steps = round(duration / dt)
    every = max(1, round(math.sqrt(steps)))
    loss = wc.diff.PositionLoss(scene.cloth.positions)
    times, ratios = {}, {}
    for label, tau in (("limiter", 0.1), ("no limiter", None)):
        sim = wc.Simulator(scene, dt=dt, strain_limit=tau, device=device)
        times[f"forward ({label})"] = _timed(lambda sim=sim: sim.step(steps), device, repeats)

        def grad(checkpoint_every, tau=tau, scenes=scene):
            return lambda: wc.diff.value_and_grad(scenes, loss, _WRT, duration=duration, dt=dt, device=device,
                                                  strain_limit=tau, checkpoint_every=checkpoint_every)

        times[f"value_and_grad ({label})"] = _timed(grad(None), device, repeats)
        if paired:
            ratios[label] = paired_ratios(lambda sim=sim: sim.step(steps), grad(None), device, paired)
        if label == "limiter":
            times[f"checkpoint_every={every} ({label})"] = _timed(grad(every), device, repeats)
            times[f"{worlds} worlds ({label})"] = _timed(grad(None, scenes=[scene] * worlds), device, repeats)
    memory = {key: wc.diff.memory_estimate(scene, duration=duration, dt=dt, checkpoint_every=k)
              for key, k in (("whole tape", None), (f"checkpoint_every={every}", every))}
    return {"case": case, "steps": steps, "particles": scene.cloth.particle_count, "times": times, "paired": ratios,
            "memory": memory, "worlds": worlds, "newton": newton_peer(scene, steps, dt, device, repeats, worlds)}


def _line(label, values, reference) -> str:
    median = statistics.median(values)
    return f"  {label:34s} {median:8.3f} s ({min(values):.3f}..{max(values):.3f})  {median / reference:6.2f}x forward"


def report(result: dict) -> None:
    times, worlds = result["times"], result["worlds"]
    print(f"\n{result['case']}: {result['particles']} particles, {result['steps']} steps of 1 ms")
    for key, values in times.items():
        label = key.split(" (")[1].rstrip(")")
        line = _line(key, values, statistics.median(times[f"forward ({label})"]))
        if key.startswith(f"{worlds} worlds"):
            line += f"  {worlds / statistics.median(values):.2f} worlds/s (1 world: " \
                    f"{1 / statistics.median(times['value_and_grad (limiter)']):.2f}/s)"
        print(line)
    for label, values in result["paired"].items():
        print(f"  paired gradient / forward ({label}): {statistics.median(values):.2f}x "
              f"({min(values):.2f}..{max(values):.2f}, {len(values)} pairs)")
    for key, m in result["memory"].items():
        print(f"  tape, {key:24s} {m['bytes_per_step'] / 1e3:8.1f} kB/step x {m['taped_steps']} taped steps, "
              f"checkpoints {m['checkpoint_bytes'] / 1e6:.2f} MB, peak {m['peak_bytes'] / 1e6:.2f} MB "
              f"(the GPU's taped path)")
        fused = m["cpu_fused"]
        if fused is not None:
            kept = "rows, spring lengths, sweep log kept" if fused["keeps_rows"] \
                else "end State kept, step run again in reverse"
            print(f"  CPU fused, {key:19s} {fused['bytes_per_step'] / 1e3:8.1f} kB/step ({kept}), "
                  f"peak {fused['peak_bytes'] / 1e6:.2f} MB")
    peer = result["newton"]
    if "error" in peer:
        print(f"  Newton SolverSemiImplicit: did not run ({peer['error']})")
        return
    forward = statistics.median(peer["forward"])
    print(_line("Newton forward", peer["forward"], forward))
    print(_line("Newton forward + backward", peer["gradient"], forward)
          + f"  (gradient finite and nonzero: {peer['finite']}; {peer['bytes_per_step'] / 1e3:.1f} kB/step)")
    print(_line(f"Newton {worlds} worlds", peer["batched"], forward)
          + f"  {worlds / statistics.median(peer['batched']):.2f} worlds/s")
    newton = statistics.median(peer["gradient"])
    free, limited = (statistics.median(times[f"value_and_grad ({k})"]) for k in ("no limiter", "limiter"))
    print(f"  ours / Newton, gradient time: without a limiter {free / newton:.2f}, "
          f"with ours' limiter {limited / newton:.2f}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--case", nargs="+", default=["paper"], choices=["paper", "lattice"])
    parser.add_argument("--size", type=int, default=256, help="the lattice case's particles per side")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--worlds", type=int, default=8, help="worlds in the batched gradient")
    parser.add_argument("--duration", type=float, default=None, help="seconds simulated (default: the case's)")
    parser.add_argument("--paired", type=int, default=0,
                        help="also this many paired gradient / forward ratios (CPU time on the CPU)")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"Warp {wp.config.version}, device {wp.get_device(args.device).name}, "
          f"{time.strftime('%Y-%m-%d %H:%M')}, load average {load:.1f}")
    for case in args.case:
        report(measure(case, args.device, args.repeats, args.duration, args.size, args.worlds, args.paired))


if __name__ == "__main__":
    main()
