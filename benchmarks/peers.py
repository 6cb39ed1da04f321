"""Our cloth against the peers users pick for cloth with contact, in one run: MuJoCo's flex on the CPU
(``--peer mujoco``), MuJoCo Warp's flex (``--peer mujoco_warp``) and Newton's VBD cloth
(``--peer newton_vbd``), on the same device, at the same dt (1 ms), with self-collision off and on.

Cloths (``--cloths``): "towel", 30 x 30 at 2 cm (0.58 m, 2 mm thick, 0.067 kg), and "paper", the seed
paper's 10 x 5 at 80 mm; or "NXxNY@SPACING". Scenes (``--scenes``): "hang", held by its two top corners;
"drop", flat, 5 cm above a 0.4 x 0.4 m box. How the MuJoCo flex (and Newton's membrane) is matched to our
strain-limited spring lattice, with the same mass, pins and sag, is in benchmarks/peers_models.py's
docstring; in short: the shell's Young's modulus is the one whose hung cloth settles as low as ours
(measured by bisection from the physics estimate rho g H / (2 tau t); ``--calibrate`` measures it again),
our dampers as the flex's edge damping, our air drag as each vertex's joint damping, no Rayleigh damping
(MuJoCo applies it explicitly and our springs' d/k makes it diverge), MuJoCo's semi-implicit "Euler".

Every repeat times ``--steps`` steps of ours and then of each peer (in one call each, or in calls of
``--chunk`` steps; so each ratio comes from one stretch of the machine's load) and then checks each for
instability (MuJoCo's reset warning, non-finite values, kinetic energy above what gravity released): an
unstable run is reported with its reason and not timed further, never counted as a rate. Printed:
world-steps/s, the median ratio ours/peer and its spread (min..max over repeats), and how far the hung
shapes are apart after ``--settle`` s (max and RMS over particles matched by rest position, and each
side's lowest point). Results: ``--out``/peers_<device>.{csv,json}.

    python benchmarks/peers.py --peer mujoco --device cpu --repeats 5
    python benchmarks/peers.py --peer mujoco --cloths paper --chunk 33 --fused off   # frames, unfused
    python benchmarks/peers.py --peer mujoco_warp newton_vbd --device cuda --worlds 1 32 512 4096
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import sys
import time

import numpy as np
from common import describe_machine, write_results
from peers_models import MuJoCo, Ours, calibrate_young, cloth_spec, matched_flex, matching

PEERS = ("mujoco", "mujoco_warp", "newton_vbd")
CLOCKS = {"wall": time.perf_counter, "thread": time.thread_time}


def make_peer(name: str, spec, worlds: int, device: str, stretch: str):
    if name == "mujoco":
        return MuJoCo(spec, worlds, device, stretch)
    from peers_gpu import MuJoCoWarp, NewtonVBD

    return {"mujoco_warp": MuJoCoWarp, "newton_vbd": NewtonVBD}[name](spec, worlds, device, stretch)


def timed(runner, steps: int, clock, chunk: int | None = None) -> float:
    """Seconds for ``steps`` steps, in calls of ``chunk`` steps (None: one call)."""
    runner.synchronize()
    calls, size = (1, steps) if not chunk else (max(1, steps // chunk), chunk)
    start = clock()
    for _ in range(calls):
        runner.step(size)
    runner.synchronize()
    return clock() - start


def hung_apart(spec, ours, peer) -> dict:
    """Max and RMS distance [mm] of the hung shapes, particles matched by rest position; lowest points [m]."""
    index = matching(ours.rest, peer.rest, spec.spacing)
    mine, theirs = ours.positions(), peer.positions()[index]
    apart = np.linalg.norm(mine - theirs, axis=1)
    return {"hung_apart_max_mm": round(1e3 * float(apart.max()), 1),
            "hung_apart_rms_mm": round(1e3 * float(np.sqrt(np.mean(apart ** 2))), 1),
            "lowest_z_ours_m": round(float(mine[:, 2].min()), 4),
            "lowest_z_peer_m": round(float(theirs[:, 2].min()), 4)}


def compare(spec, peer_names, worlds: int, device: str, steps: int, repeats: int, settle: float,
            clock=time.perf_counter, stretch: str = "matched", chunk: int | None = None, fused=None) -> list:
    """Rows (dicts) of one cloth, scene and world count: ours first, then each peer. chunk: each runner steps
    in calls of this many steps (None: all ``steps`` in one call); fused: our fused_steps option."""
    base = {"cloth": spec.label, "spacing_m": spec.spacing, "scene": spec.scene,
            "self_collision": spec.self_collision, "worlds": worlds, "device": device}
    if chunk:
        steps = max(1, steps // chunk) * chunk
        base["chunk"] = chunk
    if fused is not None:
        base["fused_steps"] = fused
    runners, rows = [Ours(spec, worlds, device, fused=fused)], []
    for name in peer_names:
        try:
            runners.append(make_peer(name, spec, worlds, device, stretch))
        except Exception as error:  # a peer not installed or not runnable here: say why, time the rest
            print(f"  {name}: not run ({type(error).__name__}: {error})", file=sys.stderr, flush=True)
            rows.append({"peer": name, **base, "error": f"{type(error).__name__}: {error}"})
    warm = max(2, steps // 10)
    unstable = {}
    for runner in list(runners):
        try:
            runner.step(warm)  # compile, load
            runner.step(steps)  # on CUDA: capture the graph the repeats replay
        except Exception as error:  # a peer that cannot step here (capture, memory): say why, time the rest
            if runner is runners[0]:
                raise
            print(f"  {runner.name}: failed to step ({type(error).__name__}: {error})", file=sys.stderr, flush=True)
            rows.append({"peer": runner.name, **base, "error": f"stepping: {type(error).__name__}: {error}"})
            runners.remove(runner)
            continue
        if reason := runner.unstable():
            unstable[runner.name] = f"{reason} (in the first {warm + steps} steps)"
    times = {runner.name: [] for runner in runners}
    for repeat in range(repeats):
        for runner in runners:
            if runner.name in unstable:
                continue
            times[runner.name].append(timed(runner, steps, clock, chunk))
            if reason := runner.unstable():  # checked outside the timing
                unstable[runner.name] = f"{reason} (by step {warm + (repeat + 2) * steps})"
    if spec.scene == "hang" and settle > 0:
        for runner in runners:
            if runner.name not in unstable:
                for _ in range(max(1, round(settle / 1e-3 / steps))):  # in chunks the captured graph replays
                    runner.step(steps)
                if reason := runner.unstable():
                    unstable[runner.name] = f"{reason} (while settling)"
    ours = runners[0]
    ours_rate = [worlds * steps / t for t in times[ours.name]]
    for runner in runners:
        row = {"peer": runner.name, **base, "steps": steps, "repeats": repeats}
        rate = [worlds * steps / t for t in times[runner.name]]
        if runner.name in unstable:
            row["unstable"] = unstable[runner.name]
        if rate and runner.name not in unstable and ours.name not in unstable:
            ratios = [a / b for a, b in zip(ours_rate, rate, strict=True)]
            row.update({"world_steps_per_s": round(statistics.median(rate), 1),
                        "ours_over_peer": round(statistics.median(ratios), 3),
                        "ratio_min": round(min(ratios), 3), "ratio_max": round(max(ratios), 3)})
            if runner is not ours and spec.scene == "hang" and settle > 0:
                row.update(hung_apart(spec, ours, runner))
        rows.append(row)
        print("  " + describe(row), file=sys.stderr, flush=True)
    return rows


def describe(row: dict) -> str:
    head = (f"{row['cloth']:>6} {row['scene']:>4} self={'on' if row['self_collision'] else 'off':3} "
            f"W={row['worlds']:<5} {row['peer']:>12}: ")
    if "error" in row:
        return head + f"not run: {row['error']}"
    if "world_steps_per_s" not in row:
        return head + f"UNSTABLE, not timed: {row.get('unstable', 'ours unstable')}"
    text = (f"{row['world_steps_per_s']:>10.1f} world-steps/s, ours/peer {row['ours_over_peer']:.2f} "
            f"({row['ratio_min']:.2f}..{row['ratio_max']:.2f})")
    if "hung_apart_max_mm" in row:
        text += (f", hung apart max {row['hung_apart_max_mm']} / rms {row['hung_apart_rms_mm']} mm, lowest "
                 f"{row['lowest_z_ours_m']} / {row['lowest_z_peer_m']} m")
    return head + text


def table(rows: list) -> str:
    """The compact ratio table: one line per (cloth, scene, self-collision, W, peer)."""
    lines = [f"{'cloth':>6} {'scene':>5} {'self':>4} {'W':>5} {'peer':>12} {'world-steps/s':>14} {'ours/peer':>9} "
             f"{'spread':>12} {'apart max/rms mm':>17}"]
    for row in rows:
        key = (f"{row['cloth']:>6} {row['scene']:>5} {'on' if row['self_collision'] else 'off':>4} "
               f"{row['worlds']:>5} {row['peer']:>12}")
        if "world_steps_per_s" not in row:
            why = f"not run: {row['error']}" if "error" in row else f"UNSTABLE: {row.get('unstable', 'ours')}"
            lines.append(f"{key} {why}")
            continue
        apart = f"{row['hung_apart_max_mm']}/{row['hung_apart_rms_mm']}" if "hung_apart_max_mm" in row else ""
        lines.append(f"{key} {row['world_steps_per_s']:>14.1f} {row['ours_over_peer']:>9.2f} "
                     f"{row['ratio_min']:>5.2f}..{row['ratio_max']:<5.2f} {apart:>17}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--peer", nargs="+", default=["mujoco"], choices=PEERS)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--worlds", type=int, nargs="+", default=[1])
    parser.add_argument("--cloths", nargs="+", default=["towel"], help="towel, paper, or NXxNY@SPACING")
    parser.add_argument("--scenes", nargs="+", default=["hang", "drop"], choices=["hang", "drop"])
    parser.add_argument("--self-collision", nargs="+", default=["off", "on"], choices=["off", "on"])
    parser.add_argument("--steps", type=int, default=500, help="steps per timed repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--chunk", type=int, default=None,
                        help="every runner steps in calls of this many steps (33: a 30 fps frame at dt 1 ms, as "
                             "Simulator.run calls it); default: all --steps in one call")
    parser.add_argument("--fused", choices=["auto", "on", "off"], default="auto",
                        help="our fused_steps option (on the CPU: a call's steps in one launch; auto: small cloths)")
    parser.add_argument("--settle", type=float, default=5.0,  # rounded to whole --steps
                        help="seconds hung after the timing before comparing the shapes (the flex settles in ~4 s); "
                             "only at the first of --worlds")
    parser.add_argument("--clock", choices=list(CLOCKS), default=None,
                        help="wall (default on CUDA) or thread: this thread's CPU time (default on the CPU, where "
                             "ours and MuJoCo both run in this thread: other jobs sharing the cores cost neither)")
    parser.add_argument("--flex-stretch", choices=["matched", "equality"], default="matched",
                        help="the flex's stretch: the matched shell, or edges held by equality constraints")
    parser.add_argument("--calibrate", action="store_true",
                        help="measure each cloth's matched Young's modulus again (bisection on the hung sag) and exit")
    parser.add_argument("--time-limit", type=float, default=None,
                        help="seconds: start no new configuration after this (the rows so far are kept)")
    parser.add_argument("--table", metavar="JSON", help="print the ratio table of a results file and exit")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args(argv)
    if args.table:
        with open(args.table) as results:
            saved = json.load(results)
        print(f"machine: {saved['meta']}")
        print(table(saved["rows"]))
        return 0
    if args.calibrate:
        for name in args.cloths:
            spec = cloth_spec(name, "hang", False)
            ours = Ours(spec, 1, "cpu")
            ours.step(3000)
            lowest = float(ours.positions()[:, 2].min())
            young = calibrate_young(spec, lowest)
            print(f"{name}: E = {young:.0f} Pa (estimate {matched_flex(spec).young_estimate:.0f}); "
                  f"ours hangs to z = {lowest:.4f} m")
        return 0
    clock_name = args.clock or ("wall" if "cuda" in args.device else "thread")
    machine = describe_machine(args.device)
    machine.update(load_average_at_start=[round(v, 2) for v in os.getloadavg()], clock=clock_name,
                   flex_stretch=args.flex_stretch, command=" ".join(sys.argv))
    print(f"machine: {machine}", flush=True)
    rows, started = [], time.perf_counter()
    device_tag = "cuda" if "cuda" in args.device else "cpu"
    # Self-collision outermost: its first value's rows (on, in gpu_checks.sh) all come before a time limit stops.
    for self_collision, name, scene, worlds in itertools.product(args.self_collision, args.cloths, args.scenes,
                                                                 args.worlds):
        if args.time_limit and time.perf_counter() - started > args.time_limit:
            print(f"time limit {args.time_limit} s reached: {name} {scene} self={self_collision} W={worlds} "
                  "and later not run", flush=True)
            break
        spec = cloth_spec(name, scene, self_collision == "on")
        settle = args.settle if worlds == args.worlds[0] else 0.0  # the shape does not depend on W
        rows += compare(spec, args.peer, worlds, args.device, args.steps, args.repeats, settle,
                        CLOCKS[clock_name], args.flex_stretch, args.chunk,
                        {"auto": None, "on": True, "off": False}[args.fused])
        machine["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
        write_results(args.out, f"peers_{device_tag}", rows, machine)
    print(table(rows), flush=True)
    return 1 if not any("world_steps_per_s" in row and row["peer"] != "warp_cloth" for row in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
