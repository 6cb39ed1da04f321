"""wc.diff.fit recovers a hung, swung cloth's structural stiffness from positions a Simulator run produced."""

import numpy as np
import pytest

import warp_cloth as wc

TRUTH = wc.Material(density=0.2, k_structural=0.4, k_shear=0.05, k_bending=0.01, d_structural=0.01, d_shear=0.002,
                    d_bending=0.0005, air_damping=0.3)
DT, TIMES = 4e-3, [0.04, 0.08, 0.12, 0.16, 0.2]


def swung_scene():
    cloth = wc.Cloth.grid(nx=5, ny=4, spacing=0.05, material=TRUTH, origin=(0.0, 0.0, 0.5), plane="xz")
    scene = wc.Scene(cloth)
    scene.pin([0, 4])
    return scene


def observed(scene, swing):
    """Positions at TIMES of a normal Simulator run (the observation is not made by the code under test)."""
    sim = wc.Simulator(scene, dt=DT, device="cpu")
    sim.set_velocities(swing)
    frames = []
    for t in TIMES:
        sim.step(round(t / DT) - sim.steps)
        frames.append(sim.positions())
    return np.stack(frames)


def test_a_fit_from_three_times_off_recovers_the_stiffness_within_two_percent():
    scene = swung_scene()
    swing = np.tile([0.0, 0.8, 0.0], (scene.cloth.particle_count, 1))
    loss = wc.diff.PositionLoss(observed(scene, swing), times=TIMES)
    starts = [{"k_structural": 3.0 * TRUTH.k_structural}, {"k_structural": TRUTH.k_structural / 3.0}]
    result = wc.diff.fit(scene, loss, starts, duration=TIMES[-1], dt=DT, iterations=40, learning_rate=0.1,
                         initial_velocities=swing, device="cpu")
    assert result.values["k_structural"] == pytest.approx(TRUTH.k_structural, rel=0.02)
    first_losses, first_values = result.history[0]
    np.testing.assert_allclose(first_values["k_structural"], [1.2, 0.4 / 3.0])
    assert result.loss < 1e-3 * first_losses.min()
    assert len(result.history) == 41 and result.start in (0, 1)


def test_fit_names_what_it_cannot_fit():
    scene = swung_scene()
    loss = wc.diff.PositionLoss(scene.cloth.positions)
    for start, word in (({"wind": 1.0}, "wind"), ({"density": -1.0}, "density"), ([], "start"),
                        ([{"density": 0.1}, {"k_shear": 0.1}], "same parameters")):
        with pytest.raises(wc.ConfigurationError, match=word):
            wc.diff.fit(scene, loss, start, duration=0.02, dt=DT, device="cpu")
