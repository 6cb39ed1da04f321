"""value_and_grad's contract: its loss is a normal run's, checkpointing changes nothing, worlds are independent,
memory is as estimated, bad input is named; the differentiable kernels compile for CUDA."""

import numpy as np
import pytest
from test_diff_gradients import DT, hanging_scene, moving_velocities, thrown_scene

import warp_cloth as wc
from warp_cloth.diff import problem as diff_problem

ALL = [name for name in wc.diff.PARAMETERS if name not in wc.diff.CONTACT_PARAMETERS]  # these scenes have no contact


def mean_squared(x, target):
    return float(np.mean(np.sum((x.astype(np.float64) - target) ** 2, axis=1)))


@pytest.mark.parametrize("make_scene", [hanging_scene, thrown_scene], ids=["hanging", "thrown"])
def test_the_loss_is_that_of_a_normal_simulator_run(make_scene, device):
    scene = make_scene()
    rng = np.random.default_rng(0)
    velocities = moving_velocities(scene, 0.3)
    target = scene.cloth.positions + rng.normal(0.0, 0.02, scene.cloth.positions.shape)
    sim = wc.Simulator(scene, dt=DT, strain_limit=0.1, device=device)
    sim.set_velocities(velocities)
    sim.step(25)
    middle = sim.positions()
    sim.step(25)
    expected = 0.5 * (mean_squared(middle, target) + mean_squared(sim.positions(), target))
    loss = wc.diff.PositionLoss(target, times=[0.025, 0.05])
    value, grads = wc.diff.value_and_grad(scene, loss, "density", duration=0.05, dt=DT, device=device,
                                          initial_velocities=velocities)
    assert value == pytest.approx(expected, rel=2e-5)
    assert isinstance(value, float) and isinstance(grads["density"], float)


def test_checkpointing_gives_the_same_loss_and_gradients_to_the_bit():
    scene = thrown_scene()
    velocities = np.tile([1.0, 0.4, -0.3], (scene.cloth.particle_count, 1)) + moving_velocities(scene, 0.05)
    points = scene.cloth.positions[::3] + 0.01
    loss = (wc.diff.PositionLoss(scene.cloth.positions + 0.02, times=[0.0, 0.007, 0.021, 0.03])
            + wc.diff.ChamferLoss(points, times=[0.014, 0.03]))
    run = {"duration": 0.03, "dt": DT, "device": "cpu", "initial_velocities": velocities}
    value, grads = wc.diff.value_and_grad(scene, loss, ALL, **run)
    for every in (1, 7, 10, 30, 100):
        checkpointed, checkpointed_grads = wc.diff.value_and_grad(scene, loss, ALL, checkpoint_every=every, **run)
        assert checkpointed == value
        for name in ALL:
            assert np.array_equal(checkpointed_grads[name], grads[name]), (every, name)
    assert all(np.any(np.asarray(grads[name]) != 0.0) for name in ALL if name != "k_bending")


def test_a_list_of_scenes_gives_one_gradient_per_world_as_each_alone():
    first = hanging_scene()
    softer = hanging_scene()
    softer.cloth.material = wc.Material(density=0.3, k_structural=0.2, k_shear=0.08, k_bending=0.02,
                                        d_structural=0.02, d_shear=0.001, d_bending=0.001, air_damping=0.1)
    softer.wind = (0.0, -1.0, 0.0)
    scenes = [first, softer]
    n = first.cloth.particle_count
    targets = [first.cloth.positions + 0.01, first.cloth.positions - 0.02]
    velocities = np.stack([moving_velocities(first, 0.2, seed=4), moving_velocities(first, 0.2, seed=5)])
    losses = [wc.diff.PositionLoss(t) for t in targets]
    run = {"duration": 0.04, "dt": DT, "device": "cpu"}
    values, grads = wc.diff.value_and_grad(scenes, losses, ALL, initial_velocities=velocities, **run)
    assert values.shape == (2,)
    assert grads["density"].shape == (2,) and grads["wind"].shape == (2, 3)
    assert grads["initial_positions"].shape == (2, n, 3)
    for w, scene in enumerate(scenes):
        alone, alone_grads = wc.diff.value_and_grad(scene, losses[w], ALL, initial_velocities=velocities[w], **run)
        assert values[w] == pytest.approx(alone, rel=1e-6)
        for name in ALL:
            np.testing.assert_allclose(grads[name][w], alone_grads[name], rtol=1e-5, atol=1e-12, err_msg=name)
    assert grads["k_structural"][0] != pytest.approx(grads["k_structural"][1], rel=1e-2)


def test_memory_estimate_is_what_a_taped_segment_holds(monkeypatch):
    scene = hanging_scene()
    held = []
    original = diff_problem.StepArrays.__init__

    def counting(self, count, sweeps, device, requires_grad, *contact):
        original(self, count, sweeps, device, requires_grad, *contact)
        if requires_grad:
            held.append(self.rows.capacity + self.rows.grad.capacity)

    monkeypatch.setattr(diff_problem.StepArrays, "__init__", counting)
    # the taped path (the GPU's); the CPU's fused run holds no StepArrays (tests/test_diff_reverse.py)
    monkeypatch.setattr(diff_problem.Problem, "fuse_steps", property(lambda self: False, lambda self, v: None),
                        raising=False)
    run = {"duration": 0.03, "dt": DT}
    loss = wc.diff.PositionLoss(scene.cloth.positions)
    for every in (None, 10):
        held.clear()
        wc.diff.value_and_grad(scene, loss, "density", device="cpu", checkpoint_every=every, **run)
        estimate = wc.diff.memory_estimate(scene, checkpoint_every=every, **run)
        assert estimate["steps"] == 30
        assert sum(held) == 30 * estimate["bytes_per_step"]  # every taped step allocated once
        assert held[0] == estimate["bytes_per_step"]
    # 12 particles: 5 rows of vec3 and their gradients per step; the 8 x 8 sweep rows once, shared.
    assert estimate["bytes_per_step"] == 5 * 12 * 12 * 2
    assert estimate["scratch_bytes"] == (8 * 8 + 1) * 12 * 12 * 2
    whole = wc.diff.memory_estimate(scene, **run)
    assert whole["peak_bytes"] == 30 * whole["bytes_per_step"] + whole["scratch_bytes"]
    assert estimate["peak_bytes"] < whole["peak_bytes"]
    unlimited = wc.diff.memory_estimate(scene, strain_limit=None, **run)
    assert unlimited["bytes_per_step"] == 3 * 12 * 12 * 2 and unlimited["scratch_bytes"] == 0


@pytest.mark.parametrize("arguments, words", [
    ({"wrt": "k_structral"}, ["wrt", "k_structural"]),
    ({"wrt": []}, ["wrt"]),
    ({"wrt": ["density", 3]}, ["wrt"]),
    ({"integrator": "rk4"}, ["integrator", "symplectic_euler"]),
    ({"checkpoint_every": 0}, ["checkpoint_every"]),
    ({"checkpoint_every": 2.0}, ["checkpoint_every"]),
    ({"duration": -1.0}, ["duration"]),
    ({"dt": 0.5}, ["dt"]),
    ({"dt": 0.05, "duration": 0.5}, ["dt", "stable"]),
    ({"strain_limit": 0.0}, ["strain_limit"]),
    ({"loss": "position"}, ["loss"]),
    ({"loss": wc.diff.PositionLoss(np.zeros((5, 3)))}, ["target"]),
    ({"loss": wc.diff.PositionLoss(np.zeros((12, 3)), times=[0.5])}, ["times"]),
    ({"loss": wc.diff.ChamferLoss(np.zeros((0, 3)))}, ["points"]),
    ({"loss": wc.diff.KeypointLoss(["nowhere"], np.zeros((1, 3)))}, ["nowhere"]),
    ({"device": "cuda:7"}, ["device"]),
    ({"initial_velocities": np.zeros((3, 3))}, ["initial_velocities"]),
])
def test_bad_arguments_get_a_configuration_error_naming_them(arguments, words):
    scene = hanging_scene()
    call = {"loss": wc.diff.PositionLoss(scene.cloth.positions), "wrt": "density", "duration": 0.01, "dt": DT,
            "device": "cpu", **arguments}
    loss, wrt = call.pop("loss"), call.pop("wrt")
    with pytest.raises(wc.ConfigurationError) as error:
        wc.diff.value_and_grad(scene, loss, wrt, **call)
    assert all(word in str(error.value) for word in words), str(error.value)


def test_an_empty_scene_list_is_refused_by_name():
    scene = hanging_scene()
    with pytest.raises(wc.ConfigurationError, match="scene"):
        wc.diff.value_and_grad([], wc.diff.PositionLoss(scene.cloth.positions), "density", duration=0.01, dt=DT)



def test_the_gpus_launch_per_colour_gives_the_cpus_gradients(monkeypatch):
    """The CUDA path (one shorten_colour launch per sweep and colour) run on the CPU against the serial sweep."""
    scene = hanging_scene()
    velocities = moving_velocities(scene, 0.2)
    loss = wc.diff.PositionLoss(scene.cloth.positions + 0.01, times=[0.02, 0.04])
    run = {"duration": 0.04, "dt": DT, "device": "cpu", "initial_velocities": velocities}
    serial_value, serial = wc.diff.value_and_grad(scene, loss, ALL, **run)
    # Problem sets serial_strain_limit = device.is_cpu; a property that ignores that and says False.
    monkeypatch.setattr(diff_problem.Problem, "serial_strain_limit", property(lambda self: False, lambda self, v: None),
                        raising=False)
    value, grads = wc.diff.value_and_grad(scene, loss, ALL, **run)
    assert value == pytest.approx(serial_value, rel=1e-6)
    for name in ALL:
        np.testing.assert_allclose(grads[name], serial[name], rtol=1e-4, atol=1e-9, err_msg=name)
