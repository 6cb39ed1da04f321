"""Where our step's time goes in the peers' scenes (benchmarks/peers.py): each recorded stage of the step plan
timed on its own, in the order a step runs them, over many steps (CPU: this thread's CPU time; CUDA: wall
time with a sync after every stage, so only the shares mean anything there). On the CPU the profile also
gives the fused step's time (``kernels/fused_step.py``: the same passes in one launch) where it applies.

``--fused-sweep``: where the fused CPU step pays, by cloth size: fused and unfused runs of the same hung
cloth timed in turn (thread CPU time), in calls of ``sim.step(1)`` and of ``sim.step(33)`` (a 30 fps frame
at dt 1 ms), self-collision off and on; the speed-up (unfused time / fused time) per repeat, median and
range. ``solvers/fused.py``'s FUSED_MAX_PARTICLES comes from this.

    python benchmarks/peers_profile.py --cloths towel paper --scenes hang drop --self-collision off on
    python benchmarks/peers_profile.py --fused-sweep --cloths paper 20x20@0.02 towel 64x64@0.02 128x128@0.02
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import sys
import time

from peers_models import Ours, cloth_spec

__all__ = ["fused_gain", "profile"]


def stage_name(stage) -> str:
    owner = getattr(stage, "__self__", None)
    if owner is not None and hasattr(owner, "kernel"):
        return owner.kernel.key
    return getattr(stage, "launch_name", getattr(stage, "__name__", "host call"))


def profile(spec, device: str = "cpu", steps: int = 500, warm: int = 200) -> dict:
    """{"step_us": total per step, "stages": [(name, us per step, launches per step)], "launches": per step}."""
    import warp as wp

    ours = Ours(spec, 1, device)
    sim = ours.sim
    sim.step(warm)
    clock = time.thread_time if not wp.get_device(device).is_cuda else time.perf_counter
    totals, counts = {}, {}
    for _ in range(steps):
        plan = sim.solver.step_plan(sim._states[0], sim._states[1], sim.control, sim.dt)
        for stage in plan:
            start = clock()
            stage()
            wp.synchronize_device(sim.device)
            name = stage_name(stage)
            totals[name] = totals.get(name, 0.0) + clock() - start
            counts[name] = counts.get(name, 0) + 1
        sim._states.reverse()
    stages = sorted(((name, 1e6 * t / steps, counts[name] / steps) for name, t in totals.items()),
                    key=lambda item: -item[1])
    result = {"cloth": spec.label, "scene": spec.scene, "self_collision": spec.self_collision,
              "step_us": round(sum(s[1] for s in stages), 1), "launches": round(sum(s[2] for s in stages), 1),
              "stages": [(name, round(us, 1), round(n, 2)) for name, us, n in stages]}
    if getattr(sim.solver, "fused", None) is not None:  # the same steps fused, in calls of `steps` substeps
        start = clock()
        sim.step(steps)
        result["fused_step_us"] = round(1e6 * (clock() - start) / steps, 1)
    return result


def fused_gain(spec, chunk: int, steps: int, repeats: int = 5) -> dict:
    """Fused against unfused (CPU, one world): us a step each and speed-ups per repeat, in calls of step(chunk)."""
    runs = {fused: Ours(spec, 1, "cpu", fused=fused).sim for fused in (True, False)}
    for sim in runs.values():
        sim.step(200)  # compile, load, settle past the first builds
    calls = max(1, steps // chunk)
    times = {True: [], False: []}
    for _ in range(repeats):
        for fused, sim in runs.items():  # in turn: each pair sees the same stretch of the machine's load
            start = time.thread_time()
            for _ in range(calls):
                sim.step(chunk)
            times[fused].append(1e6 * (time.thread_time() - start) / (calls * chunk))
    gains = [b / a for a, b in zip(times[True], times[False], strict=True)]
    return {"cloth": spec.label, "particles": spec.nx * spec.ny, "self_collision": spec.self_collision,
            "chunk": chunk, "fused_us": round(statistics.median(times[True]), 1),
            "unfused_us": round(statistics.median(times[False]), 1), "speedup": round(statistics.median(gains), 3),
            "speedup_min": round(min(gains), 3), "speedup_max": round(max(gains), 3), "repeats": repeats}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--cloths", nargs="+", default=["towel", "paper"])
    parser.add_argument("--scenes", nargs="+", default=["hang"], choices=["hang", "drop"])
    parser.add_argument("--self-collision", nargs="+", default=["off", "on"], choices=["off", "on"])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--out", default=None, help="folder for peers_profile_<device>.json")
    parser.add_argument("--fused-sweep", action="store_true", help="fused against unfused CPU steps by cloth size")
    parser.add_argument("--chunks", nargs="+", type=int, default=[1, 33], help="--fused-sweep: substeps a call")
    parser.add_argument("--repeats", type=int, default=5, help="--fused-sweep: timed pairs")
    args = parser.parse_args(argv)
    if args.fused_sweep:
        return fused_sweep(args)
    results = []
    for name, scene, self_collision in itertools.product(args.cloths, args.scenes, args.self_collision):
        result = profile(cloth_spec(name, scene, self_collision == "on"), args.device, args.steps)
        results.append(result)
        print(f"{result['cloth']} {scene} self={self_collision}: {result['step_us']} us a step, "
              f"{result['launches']} launches a step", flush=True)
        for stage, us, n in result["stages"][:10]:
            print(f"  {us:9.1f} us  x{n:<5} {stage}", flush=True)
        if "fused_step_us" in result:
            print(f"  fused: {result['fused_step_us']} us a step (sim.step({args.steps}), one launch)", flush=True)
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        from warp_cloth._atomic import write_text

        write_text(os.path.join(args.out, f"peers_profile_{'cuda' if 'cuda' in args.device else 'cpu'}.json"),
                   json.dumps({"load_average": os.getloadavg(), "argv": sys.argv, "results": results}, indent=2))
    return 0


def fused_sweep(args) -> int:
    rows = []
    for name, self_collision, chunk in itertools.product(args.cloths, args.self_collision, args.chunks):
        spec = cloth_spec(name, "hang", self_collision == "on")
        per_step_guess = 0.5e-6 * spec.nx * spec.ny + 30e-6  # s: ~0.25 s a timed run
        row = fused_gain(spec, chunk, max(chunk, int(0.25 / per_step_guess)), args.repeats)
        rows.append(row)
        print(f"{row['cloth']:>9} ({row['particles']:>5} particles) self={self_collision:3} step({chunk:>2}): fused "
              f"{row['fused_us']:9.1f} us, unfused {row['unfused_us']:9.1f} us a step, speed-up {row['speedup']:.2f} "
              f"({row['speedup_min']:.2f}..{row['speedup_max']:.2f})", flush=True)
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        from warp_cloth._atomic import write_text

        write_text(os.path.join(args.out, "fused_sweep_cpu.json"), json.dumps(
            {"load_average": os.getloadavg(), "argv": sys.argv, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
