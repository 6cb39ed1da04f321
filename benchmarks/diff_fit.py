"""Fit a swung cloth's material to what a depth camera saw: the gradient fit against today's grid search.

    python benchmarks/diff_fit.py                      # 7 x 5 cloth, 64 x 48 depth images, CPU
    python benchmarks/diff_fit.py --curl 0 --tilt 30 --frames 8 --duration 0.4 --no-fit  # round 4's observation
    python benchmarks/diff_fit.py --device cuda --nx 10 --ny 5 --width 160 --height 120 --iterations 300

The observation: a cloth hung by its top corners, released with its rows below ``--curl-from``
curled towards the camera (each segment below that row turned a further equal share, so the
bottom edge points ``--curl`` degrees from hanging; the top rows hang ``--tilt`` degrees towards
the camera), seen by a camera in front of it as ``--frames`` ray-cast depth images over
``--duration`` s (a normal Simulator run: the observation is not made by the code measured).
The curl is what makes the bending springs' damping show: the curled rows fall open and swing
back, so the springs across them change length at first order; a flat cloth swung as a pendulum
(round 4's ``--curl 0 --tilt 30``) changes their length only at second order, and d_bending could
not be told from its images.

First, how identifiable each field is from these images (forward runs and the ray caster only):
the mean squared depth change [m^2] at the observed returns when a field alone changes 5 %
("alone"), and when the other six are re-fitted to hide it (``log(1.05)^2 / (F^-1)_ii``, F the
Gauss-Newton matrix of the depth images in log-parameters from central differences,
"re-fitted"); the true material's depth loss (the surrogate's floor, printed at the end) is the
scale to compare with. Then both methods start from the true material with every fitted field off by
``--off`` (alternately times and divided by it). The gradient method
(``fit_material(method="gradient")``) fits k and d of the three spring types and the density at
once, in stages of growing length (``--horizons``, then the whole sequence; ``--iterations`` L-BFGS
runs each), then ``--polish`` Levenberg-Marquardt iterations over the whole sequence (Gauss-Newton
steps on the depth residuals, which cross the narrow valley where L-BFGS stalls with the dampings
off). The grid search (the default method) fits what it can: one scale per group in turn
("structural", "shear", "bending", "density"), each against the last image, the damping left at its
start. Printed side by side: the error per parameter, simulated seconds (forward runs x worlds x
duration; the gradient method's L-BFGS runs each add a backward pass, its polish is forward only) and
wall time, then the gradient fit's final loss against the true material's.
``--dt`` stays below the truth's stable step (1.7 ms): at 2 ms a candidate 5 % stiffer, lighter or
more damped went unstable at the edge particles and ran into the strain limiter, a cliff in the
loss.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # run from a checkout too
import warp as wp

import warp_cloth as wc
from warp_cloth.vision import Camera, fit_material, render_depth

__all__ = ["main"]

# A light, stretchy knit: 200 g/m^2; 40 N/m per structural spring is a 2D tensile stiffness of 40 N/m (jersey
# knits stretch ~10 % under a few N per metre); shear and bending 8x and 80x weaker; each spring's damping ratio
# d / (2 sqrt(k m)) at a 0.5 g particle is 0.07, 0.05 and 0.03 (warp_cloth/materials.py aims its presets at ~0.05).
# Stiff enough that the strain limiter never acts in the observed run (largest strain 8.6 %): through
# the limiter's active set the gradient of the weak parameters is off (d_bending's by 3x at k = 4).
TRUTH = wc.Material(density=0.2, k_structural=40.0, k_shear=5.0, k_bending=0.5, d_structural=0.02, d_shear=0.005,
                    d_bending=0.001, air_damping=0.3)
# The release (see curled_rows): the rows below row 1 curled towards the camera, the bottom edge turned 80 deg.
# No segment turns past 90 deg, so the cloth does not hide part of itself from the camera (the soft z-buffer
# blends layers closer than its temperature: a 130 deg curl raised the true material's loss 4000x).
RELEASE = {"tilt_deg": 0.0, "curl_deg": 80.0, "curl_from": 1}
FIELDS = ("k_structural", "k_shear", "k_bending", "d_structural", "d_shear", "d_bending", "density")
GRID_GROUPS = (("structural", "k_structural"), ("shear", "k_shear"), ("bending", "k_bending"), ("density", "density"))


def curled_rows(ny: int, spacing: float, tilt_deg: float, curl_deg: float, curl_from: int) -> tuple:
    """(y, z) [m] of each row of a cloth hanging from z = 0.6 at y = 0: the segment from row j - 1 to row j
    points ``tilt + curl * max(j - curl_from, 0) / (ny - 1 - curl_from)`` degrees from straight down towards
    -y (the camera). Lengths along the cloth are kept, so no structural or shear spring starts stretched."""
    share = curl_deg / max(ny - 1 - curl_from, 1)
    y, z = np.zeros(ny), np.full(ny, 0.6)
    for j in range(1, ny):
        angle = np.deg2rad(tilt_deg + share * max(j - curl_from, 0))
        y[j], z[j] = y[j - 1] - spacing * np.sin(angle), z[j - 1] - spacing * np.cos(angle)
    return y, z


def hung(nx: int, ny: int, spacing: float, tilt_deg: float, curl_deg: float = 0.0, curl_from: int = 0):
    """``material -> (Scene, start positions)``: an nx x ny cloth hung by its top corners, released from
    the shape of ``curled_rows`` (the make_scene both methods get)."""
    y, z = curled_rows(ny, spacing, tilt_deg, curl_deg, curl_from)

    def make_scene(material):
        cloth = wc.Cloth.grid(nx=nx, ny=ny, spacing=spacing, material=material, origin=(0.0, 0.0, 0.6), plane="xz")
        scene = wc.Scene(cloth)
        scene.pin(["top_left", "top_right"])
        rows = np.arange(cloth.particle_count) // nx
        return scene, np.stack([cloth.positions[:, 0], y[rows], z[rows]], axis=1)
    return make_scene


def observe(make_scene, material, camera, times, dt, device, strain: bool = False):
    """(depth images (T, H, W) [m] at ``times`` [s], the largest structural/shear strain over every step if
    ``strain``, else 0)."""
    scene, start = make_scene(material)
    sim = wc.Simulator(scene, dt=dt, device=device)
    sim.set_positions(start)
    frames, largest = [], 0.0
    for t in times:
        for _ in range(round(t / dt) - sim.steps) if strain else ():
            sim.step(1)
            largest = max(largest, float(scene.cloth.strain(sim.positions()).max()))
        sim.step(round(t / dt) - sim.steps)
        frames.append(render_depth(sim, camera))
    return np.stack(frames), largest


def sensitivity(make_scene, images, camera, times, dt, device, change: float = 1.05) -> tuple:
    """Per field of FIELDS, the mean squared depth change [m^2] at the observed returns for a ``change`` of it
    alone, and with the other fields re-fitted to hide it (Gauss-Newton, central differences in
    log-parameters; pixels whose return appears or vanishes are left out). Two (7,) arrays."""
    seen = images > 0
    columns = []
    for name in FIELDS:
        up, down = (observe(make_scene, dataclasses.replace(TRUTH, **{name: getattr(TRUTH, name) * c}), camera,
                            times, dt, device)[0] for c in (change, 1.0 / change))
        both = (up > 0) & (down > 0)
        columns.append(np.where(both, (up - down) / (2.0 * np.log(change)), 0.0)[seen])
    jacobian = np.array(columns)
    gauss_newton = jacobian @ jacobian.T / seen.sum()
    step = np.log(change) ** 2
    return step * np.diag(gauss_newton), step / np.diag(np.linalg.inv(gauss_newton))


def errors_of(material) -> dict:
    return {name: 100.0 * (getattr(material, name) / getattr(TRUTH, name) - 1.0) for name in FIELDS}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nx", type=int, default=7)
    parser.add_argument("--ny", type=int, default=5)
    parser.add_argument("--spacing", type=float, default=0.05)
    parser.add_argument("--width", type=int, default=64)
    parser.add_argument("--height", type=int, default=48)
    parser.add_argument("--frames", type=int, default=16)
    parser.add_argument("--duration", type=float, default=0.8)
    parser.add_argument("--dt", type=float, default=1e-3, help="[s]; the truth's stable step is 1.7 ms")
    parser.add_argument("--tilt", type=float, default=RELEASE["tilt_deg"],
                        help="the top rows' release angle [deg] towards the camera")
    parser.add_argument("--curl", type=float, default=RELEASE["curl_deg"],
                        help="the bottom edge's turn [deg] towards the camera")
    parser.add_argument("--curl-from", type=int, default=RELEASE["curl_from"],
                        help="the row below which the cloth starts curled")
    parser.add_argument("--fit-strain-limit", type=lambda v: None if v == "none" else float(v), default=0.1,
                        help="the gradient fit's strain limit (tau or 'none'); the observation's is 0.1, never reached")
    parser.add_argument("--no-fit", action="store_true", help="print the identifiability table only")
    parser.add_argument("--off", type=float, default=2.0)
    parser.add_argument("--iterations", type=int, default=40, help="gradient runs per stage")
    parser.add_argument("--horizons", type=float, nargs="*", default=[0.1, 0.2, 0.4],
                        help="the gradient fit's stages [s] before the whole duration (none: one stage)")
    parser.add_argument("--polish", type=int, default=4,
                        help="Levenberg-Marquardt iterations over the whole sequence after the stages (0: none)")
    parser.add_argument("--learning-rate", type=float, default=0.05)
    parser.add_argument("--starts", type=float, nargs="+", default=[1.0])
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    make_scene = hung(args.nx, args.ny, args.spacing, args.tilt, args.curl, args.curl_from)
    width_m, height_m = (args.nx - 1) * args.spacing, (args.ny - 1) * args.spacing
    middle = (0.5 * width_m, 0.0, 0.6 - 0.5 * height_m)
    camera = Camera.looking_at(eye=(middle[0], -1.6 * max(width_m, height_m) - 0.1, middle[2]), target=middle,
                               width=args.width, height=args.height)
    times = [args.duration * (k + 1) / args.frames for k in range(args.frames)]
    images, largest = observe(make_scene, TRUTH, camera, times, args.dt, args.device, strain=True)
    start = dataclasses.replace(TRUTH, **{name: getattr(TRUTH, name) * (args.off if k % 2 == 0 else 1.0 / args.off)
                                          for k, name in enumerate(FIELDS)})
    print(f"Warp {wp.config.version}, {wp.get_device(args.device).name}, {time.strftime('%Y-%m-%d %H:%M')}; "
          f"cloth {args.nx} x {args.ny}, {args.frames} depth images {args.width} x {args.height} over "
          f"{args.duration:g} s at dt {args.dt:g} s; released tilted {args.tilt:g} deg, "
          f"curled {args.curl:g} deg from row {args.curl_from}; start off by {args.off:g}x; "
          f"load {os.getloadavg()[0]:.1f}")
    print(f"largest structural/shear strain of the observed run: {100 * largest:.1f} % (the limiter acts at 10 %)")
    begin = time.perf_counter()
    alone, refitted = sensitivity(make_scene, images, camera, times, args.dt, args.device)
    print(f"depth change for a 5 % change [m^2] at {int((images > 0).sum())} returns "
          f"({time.perf_counter() - begin:.1f} s):")
    print(f"{'':>14} {'alone':>10} {'re-fitted':>10}")
    for name, a, r in zip(FIELDS, alone, refitted, strict=True):
        print(f"{name:>14} {a:10.2e} {r:10.2e}")
    if args.no_fit:
        return

    begin = time.perf_counter()
    gradient = fit_material(make_scene, start, images, camera=camera, method="gradient", fields=FIELDS,
                            times=times, duration=args.duration, dt=args.dt, iterations=args.iterations,
                            learning_rate=args.learning_rate, starts=args.starts, device=args.device,
                            horizons=args.horizons or None, strain_limit=args.fit_strain_limit,
                            polish=args.polish)
    gradient_wall = time.perf_counter() - begin
    stages = [h for h in args.horizons if h < args.duration] + [args.duration]
    polished = gradient.trials[-(args.polish + 1):] if args.polish else []
    lbfgs_trials = gradient.trials[:len(gradient.trials) - len(polished)]
    lbfgs_seconds = (args.iterations + 1) * len(args.starts) * sum(stages)

    # The grid search (one observation) sees the last image.
    begin = time.perf_counter()
    material, grid_runs = start, 0
    for parameter, _ in GRID_GROUPS:
        found = fit_material(make_scene, material, images[-1], camera=camera,
                             parameter=parameter, duration=args.duration, dt=args.dt, device=args.device)
        material, grid_runs = found.material, grid_runs + len(found.trials)
    grid_wall = time.perf_counter() - begin
    grid_seconds = grid_runs * args.duration

    print(f"{'parameter':>14} {'truth':>9} {'start':>9} {'gradient':>10} {'grid':>10}   (error [%])")
    ge, ce, se = errors_of(gradient.material), errors_of(material), errors_of(start)
    for name in FIELDS:
        print(f"{name:>14} {getattr(TRUTH, name):9.4g} {se[name]:+8.1f}% {ge[name]:+9.2f}% {ce[name]:+9.2f}%")
    print(f"{'simulated s':>14} {'':9} {'':9} {gradient.simulated_s:10.1f} {grid_seconds:10.1f}   (gradient: "
          f"{lbfgs_seconds:.1f} L-BFGS + as many backward, {gradient.simulated_s - lbfgs_seconds:.1f} polish)")
    print(f"{'wall s':>14} {'':9} {'':9} {gradient_wall:10.1f} {grid_wall:10.1f}")
    runs = args.iterations + 1
    for stage, horizon in enumerate(stages):  # a stage's losses are over its own horizon
        best_so_far = np.minimum.accumulate([loss for _, loss in lbfgs_trials[stage * runs:(stage + 1) * runs]])
        print(f"gradient, stage to {horizon:g} s: best loss after runs " + ", ".join(
            f"{k}: {best_so_far[k]:.2e}" for k in sorted({0, 5, 10, 25, 50, 100, 200, runs - 1}) if k < runs))
    if polished:
        print(f"Levenberg-Marquardt polish over {args.duration:g} s: loss after iterations " + ", ".join(
            f"{k}: {loss:.2e}" for k, (_, loss) in enumerate(polished)))
    truth_loss = fit_material(make_scene, TRUTH, images, camera=camera, method="gradient", fields=("density",),
                              times=times, duration=args.duration, dt=args.dt, iterations=1, learning_rate=1e-9,
                              device=args.device).trials[0][1]
    print(f"the true material's depth loss: {truth_loss:.3g} m^2 (the surrogate's floor)")
    print(f"gradient: {args.iterations} iterations x {len(args.starts)} start(s) x stages to "
          f"{', '.join(f'{h:g}' for h in stages)} s, {args.polish} polish iterations, final depth loss "
          f"{gradient.score:.3g} m^2 (RMS {np.sqrt(gradient.score) * 1e3:.2f} mm)")


if __name__ == "__main__":
    main()
