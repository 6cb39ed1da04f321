"""Levenberg-Marquardt (warp_cloth/diff/gauss_newton.py): least squares with known answers, the residuals of a run
against value_and_grad's loss, and a cloth fit where L-BFGS alone stalls and the polish reaches the truth.
"""

import dataclasses
import itertools
import sys
from pathlib import Path

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.diff.gauss_newton import levenberg_marquardt, residual_runner
from warp_cloth.diff.run import _setup
from warp_cloth.vision import Camera, fit_material, render_depth

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import diff_fit  # (the benchmark's release and truth)


def test_on_an_ill_conditioned_linear_least_squares_it_reaches_the_normal_equations_answer():
    rng = np.random.default_rng(3)
    # Columns scaled 1 .. 1e-2 and two nearly parallel: J^T J conditioned ~1e8 (the damping-stiffness valley).
    a = rng.normal(size=(40, 4)) * np.array([1.0, 0.3, 0.1, 0.01])
    a[:, 1] = a[:, 0] * 0.3 + 1e-3 * rng.normal(size=40)
    b = a @ np.array([0.5, -0.8, 0.3, 0.9]) + 1e-4 * rng.normal(size=40)  # not zero-residual
    known = np.linalg.lstsq(a, b, rcond=None)[0]  # the independent answer
    assert np.abs(known).max() < 3.0  # within reach of a few steps of at most 1 in each log-parameter

    least = float(np.sum((a @ known - b) ** 2))
    history = []
    x, loss, _ = levenberg_marquardt(lambda points: points @ a.T - b, np.zeros(4), 8,
                                     on_iteration=lambda k, value, logs: history.append(value))
    np.testing.assert_allclose(x, known, rtol=1e-5, atol=1e-8)
    assert loss == pytest.approx(least, rel=1e-6)
    assert history[5] < least * (1.0 + 1e-6)  # in five Gauss-Newton steps (measured: 5e-8 above it)


def test_on_a_nonlinear_zero_residual_problem_it_finds_the_known_parameters():
    t = np.linspace(0.0, 2.0, 30)
    truth = np.log([2.0, 3.0, 0.5])  # y = a exp(-b t) + c, in log-parameters

    def model(logs):
        a, b, c = np.exp(logs).T
        return a[:, None] * np.exp(-b[:, None] * t) + c[:, None]

    observed = model(truth[None])[0]
    history = []
    x, loss, _ = levenberg_marquardt(lambda points: model(points) - observed, np.log([1.0, 1.0, 1.0]), 30,
                                     on_iteration=lambda k, value, logs: history.append(value))
    np.testing.assert_allclose(np.exp(x), np.exp(truth), rtol=1e-5)
    assert loss < 1e-12
    assert len(history) == 31 and all(b <= a for a, b in itertools.pairwise(history))  # never rises


DT, TIMES = 1e-3, [0.05 * (k + 1) for k in range(6)]
CAMERA = Camera.looking_at(eye=(0.1, -0.45, 0.525), target=(0.1, 0.0, 0.525), width=40, height=30)
CURLED = diff_fit.hung(5, 4, 0.05, **diff_fit.RELEASE)


def depth_images(material):
    """(6, 30, 40) depth images [m]: a Simulator run, ray cast (not made by the code under test)."""
    scene, start = CURLED(material)
    sim = wc.Simulator(scene, dt=DT, device="cpu")
    sim.set_positions(start)
    frames = []
    for t in TIMES:
        sim.step(round(t / DT) - sim.steps)
        frames.append(render_depth(sim, CAMERA))
    return np.stack(frames)


def test_the_residuals_of_a_run_square_to_value_and_grads_depth_loss():
    images = depth_images(diff_fit.TRUTH)
    scene, start = CURLED(diff_fit.TRUTH)
    loss = wc.diff.DepthLoss(images, CAMERA, times=TIMES)
    _, problem = _setup([scene] * 2, DT, "symplectic_euler", 0.1, 4, "cpu", None, duration=TIMES[-1])
    problem.parameters["initial_positions"].assign(np.tile(start.astype(np.float32), (2, 1)))
    problem.set_value("d_structural", [0.02, 0.05])
    residuals = residual_runner(problem, loss, round(TIMES[-1] / DT))()
    # The fused forward and reverse run (fused_run.py) of wc.diff.fit, one world each: its first loss.
    expected = [_value(dataclasses.replace(diff_fit.TRUTH, d_structural=d), loss, start) for d in (0.02, 0.05)]
    np.testing.assert_allclose(np.sum(residuals ** 2, axis=1), expected, rtol=1e-4)
    assert expected[1] > 10.0 * expected[0]  # the rows differ: each world's own parameters


def _value(material, loss, start) -> float:
    """The depth loss [m^2] of a run of ``material``, as wc.diff.fit's taped run computes it."""
    result = wc.diff.fit(CURLED(material)[0], loss, {"density": material.density}, duration=TIMES[-1], dt=DT,
                         iterations=1, learning_rate=1e-12, strain_limit_iterations=4, device="cpu",
                         initial_positions=start)
    return float(result.history[0][0][0])


def test_where_lbfgs_stalls_in_the_damping_valley_the_polish_reaches_the_truths_loss():
    images = depth_images(diff_fit.TRUTH)
    fields = diff_fit.FIELDS
    start = dataclasses.replace(diff_fit.TRUTH, **{name: getattr(diff_fit.TRUTH, name) * (2.0 if k % 2 == 0 else 0.5)
                                                   for k, name in enumerate(fields)})
    result = fit_material(CURLED, start, images, camera=CAMERA, method="gradient", fields=fields, times=TIMES,
                          duration=TIMES[-1], dt=DT, iterations=20, horizons=(0.05, 0.1, 0.15, 0.2), polish=4,
                          device="cpu")
    truth = _value(diff_fit.TRUTH, wc.diff.DepthLoss(images, CAMERA, times=TIMES), CURLED(diff_fit.TRUTH)[1])
    assert len(result.trials) == 5 * 21 + 5  # five L-BFGS stages, then the polish's start and four iterations
    stalled_loss, stalled = result.history[-5][0][0], result.history[-5][1]  # where L-BFGS left it
    # Measured: 2.3e-9 m^2 against the truth's 7.1e-10; d_structural -50 %, d_bending -48 %, the rest within 2 %.
    assert stalled_loss > 3.0 * truth
    assert abs(stalled["d_structural"][0] / diff_fit.TRUTH.d_structural - 1.0) > 0.2
    # The polish goes below the truth's own loss (measured 6.95e-10): the surrogate's minimum, found.
    assert result.score <= truth
    errors = diff_fit.errors_of(result.material)
    for name in ("k_structural", "k_shear", "k_bending", "density"):
        assert abs(errors[name]) < 1.0, (name, errors[name])  # measured within 0.19 %
    for name in ("d_structural", "d_shear", "d_bending"):
        assert abs(errors[name]) < 8.0, (name, errors[name])  # measured -1.7, +1.9, -5.3 % (6 small images)


def test_polish_and_the_lm_optimizer_are_refused_by_name():
    images = depth_images(diff_fit.TRUTH)[:2]
    common = {"camera": CAMERA, "duration": TIMES[1], "dt": DT, "device": "cpu"}
    gradient = {"method": "gradient", "times": TIMES[:2]}
    for kwargs, word in (({"polish": 2}, "polish"),  # a gradient-only option
                         ({**gradient, "polish": -1}, "polish"),
                         ({**gradient, "polish": 1.5}, "polish"),
                         ({**gradient, "polish": 2, "optimizer": "lm"}, "polish"),
                         ({**gradient, "optimizer": "gauss"}, "optimizer")):
        with pytest.raises(wc.ConfigurationError, match=word):
            fit_material(CURLED, diff_fit.TRUTH, images, **{**common, **kwargs})
    points = np.zeros((20, 3))  # an observation of points: compared by Chamfer distance, no residuals
    for kwargs in ({"polish": 2}, {"optimizer": "lm"}):
        with pytest.raises(wc.ConfigurationError, match=next(iter(kwargs))):
            fit_material(CURLED, diff_fit.TRUTH, points, method="gradient", duration=0.01, dt=DT, device="cpu",
                         **kwargs)
    with pytest.raises(wc.ConfigurationError, match="ChamferLoss"):
        wc.diff.fit(CURLED(diff_fit.TRUTH)[0], wc.diff.ChamferLoss(np.zeros((3, 3))), {"density": 0.2},
                    duration=0.01, dt=DT, optimizer="lm", device="cpu")
