"""Material fitting: one failing scale fails alone (recorded with its reason), the fit goes on; all failing raises."""

import math

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.vision.fitting import FitFailed

BASE = wc.Material(density=0.2, k_structural=50.0, k_shear=5.0, k_bending=0.5, d_structural=0.01,
                   d_shear=0.001, d_bending=0.0001, air_damping=0.05, thickness=0.002)
DURATION = 0.3


def _scene(material):
    cloth = wc.Cloth.grid(nx=5, ny=4, spacing=0.05, material=material, origin=(0, 0, 1.0), plane="xy")
    return wc.Scene(cloth, gravity=(0.0, 0.0, -9.81)).pin([0, 4])


def _observed(device, dt):
    sim = wc.Simulator(_scene(BASE), dt=dt, device=device, strain_limit=None)
    sim.run(DURATION, fps=max(1.0, 2.0 / DURATION))
    return sim.positions()


def _fit(make_scene, observed, device, dt, **options):
    return wc.vision.fit_material(make_scene, BASE, observed, duration=DURATION, dt=dt, rounds=2, points=5,
                                  span=8.0, device=device, strain_limit=None, **options)


def test_a_scale_whose_scene_cannot_be_built_fails_alone_and_the_fit_goes_on(device):
    dt = 1e-3

    def fragile(material):
        if material.k_structural > 3.0 * BASE.k_structural:
            raise ValueError("this rig cannot hold so stiff a cloth")
        return _scene(material)

    fit = _fit(fragile, _observed(device, dt), device, dt)
    too_stiff = sorted(s for s, _ in fit.trials if s > 3.0)
    assert too_stiff, "the trials must reach the scales the scene refuses"
    assert sorted(s for s, _ in fit.failed) == too_stiff
    assert all(r == "make_scene: ValueError: this rig cannot hold so stiff a cloth" for _, r in fit.failed)
    assert all(math.isinf(score) for s, score in fit.trials if s > 3.0)
    assert abs(math.log(fit.scale)) < math.log(1.1), fit.trials  # the observation's own stiffness
    assert fit.score < 1e-3


def test_a_scale_the_simulator_refuses_or_that_diverges_fails_alone(device):
    # dt at 0.9 of scale 1's stable step: scale 8 is refused (dt beyond 2x its stable step) and
    # scale ~2.8-4.8 may run past its stable step and diverge (frozen); either fails alone.
    dt = 0.9 * wc.stable_dt(_scene(BASE), "symplectic_euler").dt
    fit = _fit(_scene, _observed(device, dt), device, dt)
    reasons = dict(fit.failed)
    assert 8.0 in {round(s, 6) for s in reasons}
    refused = next(r for s, r in fit.failed if round(s, 6) == 8.0)
    assert "stable step" in refused
    assert set(reasons) == {s for s, score in fit.trials if math.isinf(score)}
    assert abs(math.log(fit.scale)) < math.log(1.1), fit.trials
    assert fit.material.k_structural == pytest.approx(BASE.k_structural * fit.scale)


def test_every_scale_failing_raises_with_each_reason(device):
    def broken(material):
        raise RuntimeError(f"no rig for k = {material.k_structural:g}")

    with pytest.raises(FitFailed, match=r"every stiffness scale tried failed \(5 of them\).*no rig for k") as caught:
        _fit(broken, np.zeros((20, 3)), device, 1e-3)
    assert len(caught.value.failed) == 5
    assert all("RuntimeError: no rig for k" in reason for _, reason in caught.value.failed)


def test_the_fit_never_returns_a_scale_scoring_worse_than_one_it_tried(device):
    # The observation is the base material itself, so scale 1.0 is among the trials and scores ~0; the last
    # round's parabola through a V-shaped Chamfer score lands beside it and scores worse: 1.0 must stand.
    dt = 1e-3
    fit = _fit(_scene, _observed(device, dt), device, dt)
    finite = [score for _, score in fit.trials if math.isfinite(score)]
    assert fit.score == min(finite), (fit.scale, fit.score, fit.trials)
    assert (fit.scale, fit.score) in [(float(s), float(score)) for s, score in fit.trials]
