"""Speed against accuracy: every integrator over a range of steps, against a converged reference.

For each scene the reference is rk4 at a step 100x smaller than the symplectic stability estimate,
checked by halving it once more. Every run records frames at 30 fps; a step dt = 1 / (30 m)
(m substeps per frame) makes frames line up exactly. Per run: wall time per simulated second,
RMS and max position error against the reference at the end and over all frames, max strain,
energy drift against the reference, diverged or not. Errors are taken over the reference's
converged horizon: the frames before halving the reference step moves it by 1 mm RMS (the whole
run when it never does); the error over the whole run is kept beside it. Writes a CSV/JSON table, a PNG of error
against cost with the Pareto front marked, and for each error budget (1 mm, 1 cm, 5 cm RMS over
the run) the fastest setting that meets it.

    python benchmarks/speed_accuracy.py --out bench_out            # CPU, about ten minutes
    python benchmarks/speed_accuracy.py --scenes hang --quick
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np
import warp as wp
from common import describe_machine, emit, write_results

import warp_cloth as wc
from warp_cloth.experiments import seed_hanging_scene

FPS = 30.0
BUDGETS_M = (0.001, 0.01, 0.05)
# Errors count only while the reference is converged: frames where halving its step moves it by
# less than this RMS. Past that horizon a slack cloth's buckling makes any one trajectory a guess.
HORIZON_TOLERANCE_M = 1.0e-3
INTEGRATORS = ("symplectic_euler", "explicit_euler", "rk4", "implicit_euler", "xpbd")


def lift_scene() -> tuple[wc.Scene, dict]:
    """A stiff cotton towel (0.3 m, 3 cm lattice) on a table, lifted by one corner at 0.5 m/s."""
    towel = wc.garments.towel(0.3, 0.3, 0.03, material=wc.materials.COTTON, origin=(0.0, 0.0, 0.7 + 0.00015))
    scene = wc.Scene(towel, ground=True, ground_height=0.7, ground_friction=0.5).pin(["top_right"])
    return scene, {"top_right": (0.0, 0.0, 0.5)}


def spread_scene() -> tuple[wc.Scene, dict]:
    """A slack cotton towel (laid at 40 % of its width) spread by two grippers pulling apart at 1 m/s.

    In 0.1 s the grippers reach 107 % of the towel's width: it ends just taut (strain limit engaged).
    """
    towel = wc.garments.towel(0.3, 0.2, 0.03, material=wc.materials.COTTON)
    x = towel.positions.copy()
    x[:, 0] = 0.15 + 0.4 * (x[:, 0] - 0.15)
    x[:, 2] = 0.7 + 0.00015
    scene = wc.Scene(towel, ground=True, ground_height=0.7, ground_friction=0.3).pin(["bottom_left", "bottom_right"])
    scene.initial_positions = x
    return scene, {"bottom_left": (-1.0, 0.0, 0.0), "bottom_right": (1.0, 0.0, 0.0)}


def hang_scene() -> tuple[wc.Scene, dict]:
    return seed_hanging_scene(), {}


SCENES = {"hang": (hang_scene, 0.5), "lift": (lift_scene, 0.3), "spread": (spread_scene, 0.1)}


def simulate(make, duration, integrator, substeps, *, iterations=8, device="cpu"):
    """Frames (list of (n, 3)), wall seconds, final simulator; or None frames if it diverged."""
    scene, grippers = make()
    dt = 1.0 / (FPS * substeps)
    try:
        sim = wc.Simulator(scene, integrator=integrator, dt=dt, strain_limit=0.1,
                           strain_limit_iterations=iterations, device=device)
    except ValueError as error:  # refused: beyond twice the stable estimate
        return None, 0.0, str(error).split(";")[0]
    if getattr(scene, "initial_positions", None) is not None:
        sim.set_positions(scene.initial_positions)
    for name, velocity in grippers.items():
        sim.set_pin_velocity([name], velocity)
    sim.step(1)  # compile and record outside the timing
    sim.set_positions(scene.initial_positions if getattr(scene, "initial_positions", None) is not None
                      else scene.cloth.positions)
    sim.set_velocities(np.zeros_like(scene.cloth.positions))
    sim.steps, sim.time = 0, 0.0
    try:
        start = time.perf_counter()
        result = sim.run(duration=duration, fps=FPS, keep_frames=True)
        wall = time.perf_counter() - start
    except wc.SimulationDiverged as error:
        return None, 0.0, f"diverged at step {error.step}"
    return {"frames": np.stack(result.positions), "sim": sim, "metrics": result.metrics}, wall, ""


def energy(sim) -> float:
    """Kinetic + gravitational + spring potential energy [J] of the current state."""
    model, cloth = sim.model, sim.scene.cloth
    x, v = sim.positions().astype(np.float64), sim.velocities().astype(np.float64)
    m = cloth.masses.astype(np.float64)
    gravity = np.asarray(sim.scene.gravity)
    pairs = model.spring_pairs_host
    rest = np.concatenate([cloth.rest_lengths(t) for t in wc.materials.SPRING_TYPES])
    stretch = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1) - rest
    return float(0.5 * (m[:, None] * v * v).sum() - (m[:, None] * x * gravity).sum()
                 + 0.5 * (model.spring_stiffness_host * stretch * stretch).sum())


def errors(frames, reference):
    d = np.linalg.norm(frames - reference, axis=2)  # (frames, particles)
    rms_each = np.sqrt((d * d).mean(axis=1))
    return {"rms_end_m": float(rms_each[-1]), "max_end_m": float(d[-1].max()),
            "rms_run_m": float(np.sqrt((rms_each * rms_each).mean())), "max_run_m": float(d.max())}


def step_lists(make, quick):
    scene, _ = make()
    model = wc.Model.from_scene(scene, "cpu")
    base = max(1, math.ceil(1.0 / (FPS * 0.9 * wc.stability.stable_step(model, "symplectic_euler").dt)))
    factors = (1, 2, 4) if quick else (1, 2, 4, 8, 16)
    explicit = [base * f for f in factors]
    implicit = sorted({max(1, base // f) for f in (64, 16, 4, 1)} | {base})
    return base, {"symplectic_euler": explicit, "explicit_euler": explicit,
                  "rk4": [max(1, round(m / math.sqrt(2.0))) for m in explicit], "implicit_euler": implicit,
                  "xpbd": implicit}


def pareto(rows):
    """Rows on the front of (cost, error): no other row is both cheaper and more accurate."""
    ok = [r for r in rows if not r["diverged"]]
    front = []
    for r in ok:
        if not any(o is not r and o["wall_per_sim_s"] <= r["wall_per_sim_s"] and o["rms_run_m"] <= r["rms_run_m"]
                   and (o["wall_per_sim_s"] < r["wall_per_sim_s"] or o["rms_run_m"] < r["rms_run_m"]) for o in ok):
            front.append(r)
    return sorted(front, key=lambda r: r["wall_per_sim_s"])


def plot(rows_by_scene, path):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no PNG (pip install 'warp-cloth[plots]')")
        return
    from warp_cloth._atomic import atomic_path

    figure, axes = plt.subplots(1, len(rows_by_scene), figsize=(5 * len(rows_by_scene), 4.2), squeeze=False)
    colors = dict(zip(INTEGRATORS, ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange"), strict=True))
    for axis, (scene, rows) in zip(axes[0], rows_by_scene.items(), strict=True):
        for integrator in INTEGRATORS:
            mine = [r for r in rows if r["integrator"] == integrator and not r["diverged"]]
            if mine:
                axis.loglog([r["wall_per_sim_s"] for r in mine], [max(r["rms_run_m"], 1e-7) for r in mine], "o",
                            color=colors[integrator], label=integrator, alpha=0.8)
        front = pareto(rows)
        axis.loglog([r["wall_per_sim_s"] for r in front], [max(r["rms_run_m"], 1e-7) for r in front], "k--",
                    linewidth=1, label="Pareto front")
        for budget in BUDGETS_M:
            axis.axhline(budget, color="grey", linewidth=0.5)
        axis.set_title(f"{scene}")
        axis.set_xlabel("wall time per simulated second [s]")
        axis.set_ylabel("RMS position error over the converged horizon [m]")
        axis.legend(fontsize=7)
    figure.tight_layout()
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=80, format="png")
    print(f"wrote {path}")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--figure", default=None, help="PNG path (default OUT/speed_accuracy.png)")
    args = parser.parse_args()
    wp.config.quiet = True
    meta = describe_machine(args.device)
    for key, value in meta.items():
        emit("machine", key, value)
    all_rows, by_scene, recommendations = [], {}, []
    for scene_name in args.scenes:
        make, duration = SCENES[scene_name]
        base, steps = step_lists(make, args.quick)
        reference_m = 100 * base
        ref, _, _ = simulate(make, duration, "rk4", reference_m, iterations=32, device=args.device)
        finer, _, _ = simulate(make, duration, "rk4", 2 * reference_m, iterations=32, device=args.device)
        ref_check = errors(finer["frames"], ref["frames"])["rms_run_m"]
        drift = np.sqrt((np.linalg.norm(finer["frames"] - ref["frames"], axis=2) ** 2).mean(axis=1))
        beyond = np.flatnonzero(drift > HORIZON_TOLERANCE_M)
        horizon = len(drift) if beyond.size == 0 else max(int(beyond[0]), 2)  # frames [0, horizon)
        emit(f"speed_accuracy.{scene_name}", "converged_horizon_s", f"{(horizon - 1) / FPS:.3g}")
        ref_energy = energy(ref["sim"])
        emit(f"speed_accuracy.{scene_name}", "reference_dt_s", f"{1 / (FPS * reference_m):.3g}")
        emit(f"speed_accuracy.{scene_name}", "reference_halving_rms_m", f"{ref_check:.3g}")
        rows = []
        for integrator in INTEGRATORS:
            for m in steps[integrator]:
                for iterations in ((2, 8) if integrator == "symplectic_euler" else (8,)):
                    run, wall, why = simulate(make, duration, integrator, m, iterations=iterations,
                                              device=args.device)
                    row = {"scene": scene_name, "integrator": integrator, "dt_s": 1.0 / (FPS * m),
                           "strain_iterations": iterations, "diverged": run is None, "why": why}
                    if run is not None:
                        whole = errors(run["frames"], ref["frames"])
                        row.update(errors(run["frames"][:horizon], ref["frames"][:horizon]))
                        row.update(rms_whole_run_m=whole["rms_run_m"], horizon_s=(horizon - 1) / FPS)
                        row.update(wall_per_sim_s=wall / duration, max_strain=run["metrics"]["max_strain"],
                                   energy_drift=abs(energy(run["sim"]) - ref_energy) / max(abs(ref_energy), 1e-12))
                    rows.append(row)
                    label = f"speed_accuracy.{scene_name}.{integrator}.dt{row['dt_s']:.2e}.it{iterations}"
                    if run is None:
                        emit(label, "diverged", why)
                    else:
                        emit(label, "rms_run_mm", f"{1e3 * row['rms_run_m']:.3f}")
                        emit(label, "wall_per_sim_s", f"{row['wall_per_sim_s']:.4f}")
        by_scene[scene_name] = rows
        all_rows += rows
        ok = [r for r in rows if not r["diverged"]]
        for budget in BUDGETS_M:
            meeting = [r for r in ok if r["rms_run_m"] <= budget]
            if meeting:
                best = min(meeting, key=lambda r: r["wall_per_sim_s"])
                line = (f"{scene_name}: for {1e3 * budget:g} mm RMS, {best['integrator']} at dt = {best['dt_s']:.3g} s "
                        f"({best['strain_iterations']} strain sweeps): {best['wall_per_sim_s']:.3g} s per simulated "
                        f"second, {1e3 * best['rms_run_m']:.3g} mm")
            else:
                line = f"{scene_name}: no setting tried meets {1e3 * budget:g} mm RMS"
            recommendations.append(line)
            print(line)
    keys = ["scene", "integrator", "dt_s", "strain_iterations", "diverged", "why", "wall_per_sim_s", "horizon_s",
            "rms_end_m", "max_end_m", "rms_run_m", "max_run_m", "rms_whole_run_m", "max_strain", "energy_drift"]
    table = [{k: r.get(k, "") for k in keys} for r in all_rows]
    meta["recommendations"] = recommendations
    write_results(args.out, "speed_accuracy", table, meta)
    plot(by_scene, args.figure or os.path.join(args.out, "speed_accuracy.png"))
    print(f"\n{'scene':7} {'integrator':17} {'dt [s]':>9} {'it':>3} {'s/sim s':>9} {'RMS run mm':>11} "
          f"{'max end mm':>11} {'strain':>7} {'E drift':>8}")
    for r in all_rows:
        if r["diverged"]:
            print(f"{r['scene']:7} {r['integrator']:17} {r['dt_s']:9.2e} {r['strain_iterations']:3d}  {r['why']}")
        else:
            print(f"{r['scene']:7} {r['integrator']:17} {r['dt_s']:9.2e} {r['strain_iterations']:3d} "
                  f"{r['wall_per_sim_s']:9.4f} {1e3 * r['rms_run_m']:11.3f} {1e3 * r['max_end_m']:11.3f} "
                  f"{r['max_strain']:7.3f} {r['energy_drift']:8.3f}")


if __name__ == "__main__":
    main()
