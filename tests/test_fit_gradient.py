"""fit_material(method="gradient"): a swung, hanging cloth's stiffness and density from its depth images."""

import dataclasses

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.vision import Camera, fit_material, render_depth

# Ten times Table I-like stiffness, so that it shows in the sag and the swing (the strain limiter still
# holds a few top springs at 10 %).
TRUTH = wc.Material(density=0.2, k_structural=4.0, k_shear=0.5, k_bending=0.01, d_structural=0.01, d_shear=0.002,
                    d_bending=0.0005, air_damping=0.3)
DT, TIMES = 4e-3, [0.04, 0.08, 0.12, 0.16, 0.2]
CAMERA = Camera.looking_at(eye=(0.1, -0.45, 0.42), target=(0.1, 0.0, 0.42), width=40, height=30)


def hung(material):
    """A 5 x 4 cloth hung by its top corners."""
    cloth = wc.Cloth.grid(nx=5, ny=4, spacing=0.05, material=material, origin=(0.0, 0.0, 0.5), plane="xz")
    scene = wc.Scene(cloth)
    scene.pin(["top_left", "top_right"])
    return scene


SWING = np.tile([0.0, 0.8, 0.0], (20, 1))


def depth_images():
    """What the camera saw: a normal Simulator run, ray cast at TIMES (not made by the code under test)."""
    sim = wc.Simulator(hung(TRUTH), dt=DT, device="cpu")
    sim.set_velocities(SWING)
    frames = []
    for t in TIMES:
        sim.step(round(t / DT) - sim.steps)
        frames.append(render_depth(sim, CAMERA))
    return np.stack(frames)


def test_a_gradient_fit_from_three_times_off_recovers_stiffness_and_density_within_two_percent():
    start = dataclasses.replace(TRUTH, k_structural=3.0 * TRUTH.k_structural, density=3.0 * TRUTH.density)
    result = fit_material(hung, start, depth_images(), camera=CAMERA, method="gradient",
                          fields=("k_structural", "density"), times=TIMES, duration=TIMES[-1], dt=DT,
                          iterations=15, initial_velocities=SWING, device="cpu", progress=True)
    assert result.method == "gradient" and result.score_name == "depth_loss_m2"
    assert result.material.k_structural == pytest.approx(TRUTH.k_structural, rel=0.02)
    assert result.material.density == pytest.approx(TRUTH.density, rel=0.02)
    assert result.material.k_shear == TRUTH.k_shear  # fields not named are not touched
    assert result.values == {"k_structural": result.material.k_structural, "density": result.material.density}
    assert min(loss for _, loss in result.trials) < 1e-3 * result.trials[0][1]
    assert len(result.trials) == 16


def test_the_method_and_the_gradient_options_are_refused_by_name():
    images = np.zeros((30, 40), dtype=np.float32)
    common = {"camera": CAMERA, "duration": 0.02, "dt": DT, "device": "cpu"}
    for kwargs, word in (({"method": "adam"}, "method"), ({"method": None}, "method"), ({"method": 3}, "method"),
                         ({"iterations": 5}, "iterations"), ({"fields": ("density",)}, "fields"),
                         ({"method": "gradient", "fields": ("wind",)}, "fields"),
                         ({"method": "gradient", "fields": ()}, "fields"),
                         ({"method": "gradient", "starts": (0.0,)}, "starts"),
                         ({"method": "gradient", "iterations": 0}, "iterations"),
                         ({"method": "gradient", "learning_rate": -1.0}, "learning_rate"),
                         ({"method": "gradient", "edge_softness": 0.0}, "edge_softness"),
                         ({"method": "gradient", "initial_velocities": np.zeros((3, 3))}, "initial_velocities"),
                         ({"method": "gradient", "executor": "ray"}, "executor"),
                         ({"horizons": (0.01,)}, "horizons"),  # a gradient-only option
                         ({"method": "gradient", "horizons": (0.01,)}, "times"),  # nothing to cut without times
                         ({"method": "gradient", "times": [0.01, 0.02], "horizons": (0.015, 0.01)}, "increase"),
                         ({"method": "gradient", "times": [0.01, 0.02], "horizons": (0.03,)}, "horizons"),
                         ({"method": "gradient", "times": [0.01, 0.02], "horizons": (0.005,)}, "horizons"),
                         ({"method": "gradient", "times": [0.01, 0.02], "horizons": ()}, "horizons"),
                         ({"method": "gradient", "times": ["soon"], "horizons": (0.01,)}, "times"),
                         ({"method": "gradient", "on_divergence": "raise"}, "on_divergence")):
        with pytest.raises(wc.ConfigurationError, match=word):
            fit_material(hung, TRUTH, images, **{**common, **kwargs})


def test_lbfgs_finds_each_starts_minimum_of_rosenbrock_valleys():
    from warp_cloth.diff.lbfgs import minimise

    centres = np.array([[1.0, 1.0], [0.5, 0.25]])  # each start (row) has its own valley, minimum at its centre

    def evaluate(x):
        a, b = x[:, 0] - centres[:, 0], x[:, 1] - centres[:, 1]
        valley = b + centres[:, 1] - (a + centres[:, 0]) ** 2
        f = a ** 2 + 100.0 * valley ** 2
        df_da = 2.0 * a - 400.0 * valley * (a + centres[:, 0])
        return f, np.stack([df_da, 200.0 * valley], axis=1)

    best, losses = minimise(evaluate, np.array([[-1.2, 1.0], [2.0, -1.0]]), iterations=200, first_step=0.3)
    np.testing.assert_allclose(best, centres, atol=1e-4)
    assert np.all(losses < 1e-8)


def test_diff_fit_refuses_an_unknown_optimizer_by_name():
    with pytest.raises(wc.ConfigurationError, match="optimizer"):
        wc.diff.fit(hung(TRUTH), wc.diff.PositionLoss(np.zeros((20, 3))), {"density": 0.2}, duration=0.02, dt=DT,
                    optimizer="sgd", device="cpu")
