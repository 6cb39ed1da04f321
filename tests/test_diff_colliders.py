"""Moving (kinematic) and triangle-mesh colliders inside wc.diff: the loss is Simulator.run's, a cloth
carried on a moving box moves with it (a known answer), and the gradients match central finite
differences with the contact active."""

import numpy as np
import pytest
import trimesh

import warp_cloth as wc
from warp_cloth.colliders import Box, Mesh, Sphere

DT = 1e-3
THROW = [0.6, 0.1, -0.3]


def cloth_scene(thickness=0.004, top=0.1):
    """A 4 x 4 cloth (4 cm lattice) 0.5 mm into a surface at z = ``top`` [m], no floor."""
    material = wc.Material(density=0.2, k_structural=5.0, k_shear=0.5, k_bending=0.05, d_structural=0.02,
                           d_shear=0.002, d_bending=0.0002, air_damping=0.3, thickness=thickness)
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=0.04, material=material, origin=(-0.06, -0.06, top + 0.0015),
                          plane="xy")
    return wc.Scene(cloth, ground=False)


def rising_sweep(t):
    """0.3 m/s along x and 0.2 m/s up."""
    pose = np.eye(4)
    pose[:3, 3] = [0.3 * t, 0.0, 0.2 * t]
    return pose


def spinning_lift(t):
    """2 rad/s about z, 0.1 m/s up."""
    pose = np.eye(4)
    pose[:2, :2] = [[np.cos(2.0 * t), -np.sin(2.0 * t)], [np.sin(2.0 * t), np.cos(2.0 * t)]]
    pose[2, 3] = 0.1 * t
    return pose


def collider(kind, friction=0.5, still=False):
    """The obstacle under the cloth: its top face or pole at z = 0.1 m at t = 0."""
    if kind == "moving sphere":
        return Sphere(center=(0.0, 0.0, 0.0), radius=0.1, friction=friction, trajectory=None if still else rising_sweep)
    if kind == "moving box":
        return Box(center=(0.0, 0.0, 0.0), half_extents=(0.2, 0.2, 0.1), friction=friction,
                   trajectory=None if still else spinning_lift)
    if kind == "mesh ball":
        return Mesh(trimesh.creation.icosphere(subdivisions=3, radius=0.1), friction=friction)
    return Mesh(trimesh.creation.box(extents=(0.4, 0.4, 0.2)), friction=friction,
                trajectory=None if still or kind == "mesh box" else spinning_lift)


def scene_with(kind, friction=0.5, thickness=0.004, still=False):
    scene = cloth_scene(thickness)
    scene.add_collider(collider(kind, friction, still))
    return scene


def mean_squared(x, target) -> float:
    return float(np.mean(np.sum((np.asarray(x, dtype=np.float64) - target) ** 2, axis=1)))


@pytest.mark.parametrize("kind", ["moving sphere", "moving box", "mesh ball", "moving mesh box"])
def test_a_moving_or_mesh_collider_run_is_the_simulator_run(kind, device):
    scene = scene_with(kind)
    velocities = np.tile(THROW, (scene.cloth.particle_count, 1))
    sim = wc.Simulator(scene, dt=DT, strain_limit=0.1, device=device)
    sim.set_velocities(velocities)
    sim.run(duration=0.1, fps=30.0)
    x = sim.positions()
    target = scene.cloth.positions + np.array([0.02, 0.0, 0.01])
    run = {"duration": 0.1, "dt": DT, "fps": 30.0, "device": device, "initial_velocities": velocities}
    value, _ = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(target), "density", **run)
    assert value == pytest.approx(mean_squared(x, target), rel=1e-5)
    apart, _ = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(x), "density", **run)
    assert apart < 1e-12  # every particle where the Simulator put it (1e-6 m)
    if kind.startswith("moving"):  # the motion counts: the same collider held at its t = 0 pose differs
        still, _ = wc.diff.value_and_grad(scene_with(kind, still=True), wc.diff.PositionLoss(x), "density", **run)
        assert still > 1e-6
    else:  # the mesh counts: the cloth stays outside the (faceted, 0.1 m) ball, which free fall would enter
        assert np.linalg.norm(x, axis=1).min() > 0.099
        assert np.linalg.norm(_free_fall(velocities), axis=1).min() < 0.09


def _free_fall(velocities):
    scene = cloth_scene()
    sim = wc.Simulator(scene, dt=DT, strain_limit=0.1, device="cpu")
    sim.set_velocities(velocities)
    sim.run(duration=0.1, fps=30.0)
    return sim.positions()


def test_a_cloth_on_a_moving_box_is_carried_with_it():
    # Known answer: a cloth lying on a box that slides at 0.2 m/s along x, started with the box's
    # velocity and held by friction 1, moves 2 cm along x in 0.1 s; on the box held still it stops.
    def conveyor(t):
        pose = np.eye(4)
        pose[0, 3] = 0.2 * t
        return pose

    scene = cloth_scene()
    scene.add_collider(Box(center=(0.0, 0.0, 0.0), half_extents=(0.2, 0.2, 0.1), friction=1.0, trajectory=conveyor))
    start = scene.cloth.positions.astype(np.float64)
    carried = start + [0.02, 0.0, 0.0005]  # and lifted to the contact radius (2 mm) above the top face
    run = {"duration": 0.1, "dt": DT, "fps": 30.0, "device": "cpu",
           "initial_velocities": np.tile([0.2, 0.0, 0.0], (scene.cloth.particle_count, 1))}
    value, _ = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(carried), "density", **run)
    assert value < (2e-5) ** 2
    still = cloth_scene()
    still.add_collider(Box(center=(0.0, 0.0, 0.0), half_extents=(0.2, 0.2, 0.1), friction=1.0))
    stopped, _ = wc.diff.value_and_grad(still, wc.diff.PositionLoss(carried), "density", **run)
    assert stopped > (5e-3) ** 2


@pytest.mark.parametrize("kind, name", [("moving box", "collider_friction"), ("moving box", "initial_velocities"),
                                        ("moving box", "thickness"), ("mesh box", "collider_friction"),
                                        ("mesh box", "thickness")])
def test_moving_and_mesh_collider_gradients_match_finite_differences(kind, name):
    scene = scene_with(kind)
    velocities = np.tile(THROW, (scene.cloth.particle_count, 1))
    loss = wc.diff.PositionLoss(scene.cloth.positions + np.array([0.02, 0.0, 0.01]))
    run = {"duration": 0.05, "dt": DT, "fps": 30.0, "device": "cpu"}
    _, grads = wc.diff.value_and_grad(scene, loss, name, initial_velocities=velocities, **run)
    direction = np.random.default_rng(3).normal(size=velocities.shape)

    def loss_at(h):
        if name == "initial_velocities":
            return wc.diff.value_and_grad(scene, loss, "density", initial_velocities=velocities + h * direction,
                                          **run)[0]
        changed = scene_with(kind, friction=0.5 + h) if name == "collider_friction" else scene_with(
            kind, thickness=0.004 + h)
        return wc.diff.value_and_grad(changed, loss, "density", initial_velocities=velocities, **run)[0]

    analytic = {"collider_friction": lambda g: float(g[0]), "thickness": float,
                "initial_velocities": lambda g: float(np.sum(g * direction))}[name](grads[name])
    assert analytic != 0.0
    h = 1e-4 if name == "thickness" else 3e-3
    assert (loss_at(h) - loss_at(-h)) / (2.0 * h) == pytest.approx(analytic, rel=1e-2)


@pytest.mark.parametrize("options, words", [({"fps": 0.0}, ["fps", "> 0"]), ({"fps": 30.0, "dt": 0.05,
                                                                                "duration": 0.1},
                                                                               ["dt", "frame", "moving colliders"])])
def test_bad_frame_rates_with_a_moving_collider_are_named(options, words):
    scene = scene_with("moving sphere")
    run = {"duration": 0.01, "dt": DT, "device": "cpu", **options}
    with pytest.raises(wc.ConfigurationError) as error:
        wc.diff.value_and_grad(scene, wc.diff.PositionLoss(scene.cloth.positions), "density", **run)
    assert all(word in str(error.value) for word in words), str(error.value)


def test_worlds_with_different_moving_colliders_give_each_its_own_run():
    scenes = [scene_with("moving sphere"), scene_with("moving box")]
    velocities = np.tile(THROW, (scenes[0].cloth.particle_count, 1))
    loss = wc.diff.PositionLoss(scenes[0].cloth.positions + np.array([0.02, 0.0, 0.01]))
    run = {"duration": 0.05, "dt": DT, "fps": 30.0, "device": "cpu"}
    values, grads = wc.diff.value_and_grad(scenes, loss, ["collider_friction", "initial_velocities"],
                                           initial_velocities=np.concatenate([velocities, velocities]), **run)
    for w, scene in enumerate(scenes):
        alone, alone_grads = wc.diff.value_and_grad(scene, loss, ["collider_friction", "initial_velocities"],
                                                    initial_velocities=velocities, **run)
        assert values[w] == pytest.approx(alone, rel=1e-6)
        assert grads["collider_friction"][w] == pytest.approx(alone_grads["collider_friction"], rel=1e-5)
        np.testing.assert_allclose(grads["initial_velocities"][w], alone_grads["initial_velocities"], rtol=1e-4,
                                   atol=1e-9)
    assert abs(values[0] - values[1]) > 0.1 * values[1]


def test_fit_runs_a_moving_collider_along_its_path():
    # fit once built its Problem without the run's length: a moving collider had no frames to follow.
    scene = scene_with("moving box")
    velocities = np.tile(THROW, (scene.cloth.particle_count, 1))
    sim = wc.Simulator(scene, dt=DT, strain_limit=0.1, device="cpu")
    sim.set_velocities(velocities)
    sim.run(duration=0.1, fps=30.0)
    result = wc.diff.fit(scene, wc.diff.PositionLoss(sim.positions()), {"density": 0.3}, iterations=6, duration=0.1,
                         dt=DT, device="cpu", initial_velocities=velocities, learning_rate=0.2)
    first = result.history[0][0][0]
    assert result.loss < 0.5 * first
    assert abs(result.values["density"] - 0.2) < abs(0.3 - 0.2)
