"""The fitting benchmark's observation excites bending: d_bending shows in the depth images and a fit recovers it.

benchmarks/diff_fit.py releases a cloth hung by two corners from a curl towards the camera
(``diff_fit.RELEASE``); round 4 released it flat, tilted 30 deg, and d_bending, whose springs then
change length only at second order, could not be told from the images (its fit ended 44 % off).
Here a 5 x 4 version of that release, seen as six ray-cast depth images: d_bending's 5 % change must
move the depth well above what it moves under the flat release, and a short gradient fit of it from
2x off (in two horizons: ``fit_material(horizons=...)``) must land within 5 %.
"""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.vision import Camera, fit_material, render_depth

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import diff_fit  # (the benchmark's release and truth are what this test guards)

DT, TIMES = 1e-3, [0.05 * (k + 1) for k in range(6)]
CAMERA = Camera.looking_at(eye=(0.1, -0.45, 0.525), target=(0.1, 0.0, 0.525), width=40, height=30)
CURLED = diff_fit.hung(5, 4, 0.05, **diff_fit.RELEASE)
FLAT = diff_fit.hung(5, 4, 0.05, tilt_deg=30.0)  # round 4's release


def depth_images(make_scene, material):
    """(T, 30, 40) depth images [m] of a Simulator run, and the largest structural/shear strain on the way."""
    scene, start = make_scene(material)
    sim = wc.Simulator(scene, dt=DT, device="cpu")
    sim.set_positions(start)
    frames, largest = [], 0.0
    for t in TIMES:
        for _ in range(round(t / DT) - sim.steps):
            sim.step(1)
            largest = max(largest, float(scene.cloth.strain(sim.positions()).max()))
        frames.append(render_depth(sim, CAMERA))
    return np.stack(frames), largest


def depth_change(make_scene, name: str) -> float:
    """Mean squared depth change [m^2] at the returns both runs see when ``name`` alone grows 5 %."""
    base, _ = depth_images(make_scene, diff_fit.TRUTH)
    moved, _ = depth_images(make_scene, dataclasses.replace(diff_fit.TRUTH, **{name: getattr(diff_fit.TRUTH,
                                                                                               name) * 1.05}))
    both = (base > 0) & (moved > 0)
    return float(np.mean((moved - base)[both] ** 2))


def test_the_curled_release_starts_unstretched_keeps_off_the_limiter_and_makes_d_bending_show():
    scene, start = CURLED(diff_fit.TRUTH)
    strain = scene.cloth.strain(start, ("structural", "shear", "bending"))
    n_stretch = len(scene.cloth.springs["structural"]) + len(scene.cloth.springs["shear"])
    np.testing.assert_allclose(strain[:n_stretch], 0.0, atol=1e-6)  # a bend along rows keeps lengths in the sheet
    assert strain[n_stretch:].min() < -0.05  # ... and shortens the bending springs across the curled rows
    _, largest = depth_images(CURLED, diff_fit.TRUTH)
    assert largest < 0.095  # the strain limiter (10 %) never acts on the true run: its derivative stays exact
    curled, flat = depth_change(CURLED, "d_bending"), depth_change(FLAT, "d_bending")
    # Measured: 5.5e-11 m^2 curled, 7.8e-13 m^2 flat (the true material's surrogate loss is ~6e-10 m^2).
    assert curled > 2e-11
    assert curled > 30.0 * flat


def test_a_gradient_fit_of_d_bending_from_twice_the_truth_in_two_horizons_lands_within_five_percent():
    images, _ = depth_images(CURLED, diff_fit.TRUTH)
    start = dataclasses.replace(diff_fit.TRUTH, d_bending=2.0 * diff_fit.TRUTH.d_bending)
    result = fit_material(CURLED, start, images, camera=CAMERA, method="gradient", fields=("d_bending",),
                          times=TIMES, duration=TIMES[-1], dt=DT, iterations=6, horizons=(0.15,), device="cpu")
    assert result.material.d_bending == pytest.approx(diff_fit.TRUTH.d_bending, rel=0.05)  # measured +0.2 %
    assert result.material.k_bending == diff_fit.TRUTH.k_bending
    assert len(result.trials) == 2 * 7  # a stage over the first three images, then one over all six
