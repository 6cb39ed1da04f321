"""Grippers and colliders inside wc.diff: the loss is a Simulator run's, and the contact gradients
(gripper path waypoints, collider friction, with the contact active) match central finite differences."""

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.colliders import Box, Capsule, Sphere
from warp_cloth.grippers import Gripper

DT = 1e-3
MATERIAL = wc.Material(density=0.2, k_structural=2.0, k_shear=0.2, k_bending=0.02, d_structural=0.02,
                       d_shear=0.002, d_bending=0.0005, air_damping=0.3, thickness=0.002)


def lifted_scene(open_at=None, ground=True, friction=0.5):
    """A 4 x 3 cloth on a table, its corner 0 lifted 5 cm by a UR5's gripper (a Hang task's arm and path)."""
    cloth = wc.Cloth.grid(nx=4, ny=3, spacing=0.05, material=MATERIAL, plane="xy")
    task = wc.tasks.Hang(cloth, height=0.05, speed=0.5, grasp=0)
    scene = wc.Scene(task.cloth, ground=ground, ground_height=task.table_height, ground_friction=friction)
    scene.add_gripper(Gripper(task.gripper.arm, task.gripper.trajectory, particles=[0], open_at=open_at))
    return scene


def collider_scene(kind="sphere", friction=0.3, thickness=0.004):
    """A 4 x 4 cloth 0.5 mm into the top of a sphere, a box or a capsule (along y), to be thrown across it."""
    material = wc.Material(density=0.2, k_structural=5.0, k_shear=0.5, k_bending=0.05, d_structural=0.02,
                           d_shear=0.002, d_bending=0.0002, air_damping=0.3, thickness=thickness)
    top = {"sphere": 0.1, "box": 0.1, "capsule": 0.05}[kind]
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=0.04, material=material, origin=(-0.06, -0.06, top + 0.0015),
                          plane="xy")
    scene = wc.Scene(cloth, ground=False)
    if kind == "sphere":
        scene.add_collider(Sphere(center=(0.0, 0.0, 0.0), radius=0.1, friction=friction))
    elif kind == "box":
        scene.add_collider(Box(center=(0.0, 0.0, 0.0), half_extents=(0.2, 0.2, 0.1), friction=friction))
    else:
        scene.add_collider(Capsule(p0=(0.0, -0.2, 0.0), p1=(0.0, 0.2, 0.0), radius=0.05, friction=friction))
    return scene


def thrown_velocities(scene):
    return np.tile([0.6, 0.1, -0.3], (scene.cloth.particle_count, 1))


def mean_squared(x, target) -> float:
    return float(np.mean(np.sum((np.asarray(x, dtype=np.float64) - target) ** 2, axis=1)))


def central_difference(loss_at, h: float) -> float:
    return (loss_at(h) - loss_at(-h)) / (2.0 * h)


@pytest.mark.parametrize("open_at", [None, 0.05], ids=["held", "released"])
def test_a_gripper_run_is_the_simulator_run(open_at, device):
    scene = lifted_scene(open_at)
    sim = wc.Simulator(scene, dt=DT, strain_limit=0.1, device=device)
    result = sim.run(duration=0.1, fps=30.0, keep_frames=True)
    frames = [np.asarray(f, dtype=np.float64) for f in result.positions]
    assert frames[-1][0, 2] - frames[0][0, 2] > 0.02  # the corner was lifted: the gripper is active
    target = scene.cloth.positions + 0.01
    expected = 0.5 * (mean_squared(frames[2], target) + mean_squared(frames[-1], target))
    loss = wc.diff.PositionLoss(target, times=[2 / 30, 0.1])
    value, grads = wc.diff.value_and_grad(scene, loss, ["gripper_waypoints", "density"], duration=0.1, dt=DT,
                                          device=device, fps=30.0)
    assert value == pytest.approx(expected, rel=1e-5)
    waypoints = wc.diff.gripper_waypoints(scene)
    assert len(grads["gripper_waypoints"]) == 1 and grads["gripper_waypoints"][0].shape == waypoints[0].shape
    assert np.any(grads["gripper_waypoints"][0] != 0.0)


@pytest.mark.parametrize("strain_limit, duration, open_at, ground", [(0.1, 0.04, None, True), (None, 0.1, 0.05, False)],
                         ids=["limited-on-table", "released-in-air"])
def test_waypoint_gradients_match_finite_differences(strain_limit, duration, open_at, ground):
    # On the table without friction: with it, particles switching between sticking and sliding make
    # the loss kinked at the scale of any usable finite difference (the stick branch passes no gradient).
    scene = lifted_scene(open_at, ground, friction=0.0)
    sim = wc.Simulator(scene, dt=DT, strain_limit=strain_limit, device="cpu")
    result = sim.run(duration=duration, fps=30.0)
    assert result.metrics["steps"] > 0 and sim.positions()[0, 2] > scene.cloth.positions[0, 2] + 0.005  # lifted
    if ground:  # the far corner still lies on the table: the ground projection is active
        assert sim.positions()[-1, 2] == pytest.approx(scene.ground_height + 0.5 * MATERIAL.thickness, abs=1e-6)
    target = scene.cloth.positions + np.array([0.01, -0.02, 0.03])
    loss = wc.diff.PositionLoss(target)
    run = {"duration": duration, "dt": DT, "device": "cpu", "strain_limit": strain_limit}
    _, grads = wc.diff.value_and_grad(scene, loss, ["gripper_waypoints", "initial_positions"], **run)
    (start,) = wc.diff.gripper_waypoints(scene)
    direction = np.random.default_rng(3).normal(size=start.shape)

    def loss_at(h):
        return wc.diff.value_and_grad(scene, loss, "density", gripper_waypoints=[start + h * direction], **run)[0]

    analytic = float(np.sum(grads["gripper_waypoints"][0] * direction))
    assert analytic != 0.0
    assert central_difference(loss_at, 1e-3) == pytest.approx(analytic, rel=1e-2)


def test_moving_a_waypoint_moves_the_held_particle_as_the_path_says():
    # A waypoint displaced by d moves the tip (and the held particle) by d at that knot's time.
    scene = lifted_scene()
    (start,) = wc.diff.gripper_waypoints(scene)
    times = scene.grippers[0].trajectory.times
    assert times[0] == 0.0 and times[2] < 1.0 / 30.0
    shifted = start.copy()
    shifted[1:] += [0.0, 0.01, 0.0]  # every knot after the closing (at t = 0): the path after it moves by 1 cm
    loss = wc.diff.PositionLoss(np.zeros((1, 3)), particles=[0])
    run = {"duration": 1.0 / 30.0, "dt": DT, "device": "cpu"}
    before, _ = wc.diff.value_and_grad(scene, loss, "density", **run)
    after, _ = wc.diff.value_and_grad(scene, loss, "density", gripper_waypoints=[shifted], **run)
    sim = wc.Simulator(scene, dt=DT, device="cpu")
    sim.run(duration=1.0 / 30.0, fps=30.0)
    corner = sim.positions()[0].astype(np.float64)
    assert before == pytest.approx(float(corner @ corner), rel=1e-5)
    moved = corner + [0.0, 0.01, 0.0]
    assert after == pytest.approx(float(moved @ moved), rel=1e-5)


@pytest.mark.parametrize("kind", ["sphere", "box", "capsule"])
def test_a_collider_run_is_the_simulator_run(kind, device):
    scene = collider_scene(kind)
    velocities = thrown_velocities(scene)
    sim = wc.Simulator(scene, dt=DT, strain_limit=0.1, device=device)
    sim.set_velocities(velocities)
    sliding = []
    for _ in range(6):
        sim.step(10)
        x = sim.positions().astype(np.float64)
        on = scene.colliders[0].signed_distance(x) < 0.5 * scene.cloth.material.thickness + 1e-5
        sliding.append(np.count_nonzero(on & (np.linalg.norm(sim.velocities()[:, :2], axis=1) > 0.05)))
    assert min(sliding) > 0  # particles slide on the collider all along: contact and friction are active
    target = scene.cloth.positions + 0.01
    value, grads = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(target), "collider_friction", duration=0.06,
                                          dt=DT, device=device, initial_velocities=velocities)
    assert value == pytest.approx(mean_squared(sim.positions(), target), rel=1e-5)
    assert grads["collider_friction"].shape == (1,) and grads["collider_friction"][0] != 0.0


# The thickness (contact radius) and initial velocities only on the box's flat top: on a curved
# collider particles sliding across it leave the surface and fall back onto it from step to step,
# and those switches give the loss a slope over any finite difference that the branch derivative
# does not see (22 % on the sphere; 7 % for its initial velocities). The friction coefficient does
# not move the particles off the surface.
@pytest.mark.parametrize("kind, name", [("sphere", "collider_friction"), ("box", "collider_friction"),
                                        ("box", "thickness"), ("box", "initial_velocities")])
def test_collider_gradients_match_finite_differences(kind, name):
    velocities = thrown_velocities(collider_scene(kind))
    target = collider_scene(kind).cloth.positions + np.array([0.03, 0.0, -0.02])
    loss = wc.diff.PositionLoss(target)
    run = {"duration": 0.06, "dt": DT, "device": "cpu", "strain_limit": 0.1}
    _, grads = wc.diff.value_and_grad(collider_scene(kind), loss, name, initial_velocities=velocities, **run)
    direction = np.random.default_rng(5).normal(size=velocities.shape)

    def loss_at(h):
        scene = collider_scene(kind, 0.3 + h * (name == "collider_friction"), 0.004 + h * (name == "thickness"))
        start = velocities + h * direction * (name == "initial_velocities")
        return wc.diff.value_and_grad(scene, loss, "density", initial_velocities=start, **run)[0]

    analytic = float(np.sum(grads[name] * direction)) if name == "initial_velocities" else float(np.sum(grads[name]))
    assert analytic != 0.0
    h = 1e-4 if name == "thickness" else 1e-3
    assert central_difference(loss_at, h) == pytest.approx(analytic, rel=1e-2)


def test_worlds_with_different_colliders_give_each_its_own_gradient():
    scenes = [collider_scene("sphere"), collider_scene("box", friction=0.5)]
    velocities = thrown_velocities(scenes[0])
    loss = wc.diff.PositionLoss(scenes[0].cloth.positions + 0.01)
    run = {"duration": 0.03, "dt": DT, "device": "cpu"}
    values, grads = wc.diff.value_and_grad(scenes, loss, ["collider_friction", "density"],
                                           initial_velocities=np.concatenate([velocities, velocities]), **run)
    assert grads["collider_friction"].shape == (2, 1)
    for w, scene in enumerate(scenes):
        alone, alone_grads = wc.diff.value_and_grad(scene, loss, ["collider_friction", "density"],
                                                    initial_velocities=velocities, **run)
        assert values[w] == pytest.approx(alone, rel=1e-5)
        assert grads["collider_friction"][w] == pytest.approx(alone_grads["collider_friction"], rel=1e-4)
        assert grads["density"][w] == pytest.approx(alone_grads["density"], rel=1e-4)


def folded_scene():
    """A 3 x 6 sheet folded over itself on a frictionless floor, its top layer 0.6 collision thicknesses
    above the bottom one (the fold's particles coincide in plan)."""
    material = wc.Material(density=0.2, k_structural=2.0, k_shear=0.2, k_bending=0.02, d_structural=0.02,
                           d_shear=0.002, d_bending=0.0005, air_damping=0.3, thickness=0.01)
    cloth = wc.Cloth.grid(nx=3, ny=6, spacing=0.03, material=material, plane="xy")
    rest = cloth.positions.astype(np.float64)
    top = rest[:, 1] > 0.5 * rest[:, 1].max()
    folded = rest.copy()
    folded[top, 1] = rest[:, 1].max() - rest[top, 1]
    folded[top, 2] = 0.6 * material.thickness
    folded[:, 2] += 0.5 * material.thickness
    cloth.positions = folded.astype(np.float32)
    velocities = np.zeros_like(folded)
    velocities[top] = [0.3, 0.1, -0.05]  # the top layer slides across the bottom one
    return wc.Scene(cloth, ground=True, ground_friction=0.0), velocities


def test_self_collision_is_the_simulators_particle_pair_contact(device):
    scene, velocities = folded_scene()
    sim = wc.Simulator(scene, dt=DT, strain_limit=0.1, device=device, self_collision=True,
                       self_collision_triangles=False, self_collision_friction=0.3)
    sim.set_velocities(velocities)
    sim.step(40)
    target = scene.cloth.positions + np.array([0.02, 0.0, 0.01])
    loss = wc.diff.PositionLoss(target)
    run = {"duration": 0.04, "dt": DT, "device": device, "initial_velocities": velocities}
    value, _ = wc.diff.value_and_grad(scene, loss, "density", self_collision=True, self_collision_friction=0.3,
                                      self_collision_triangles=False, **run)
    without, _ = wc.diff.value_and_grad(scene, loss, "density", **run)
    assert value == pytest.approx(mean_squared(sim.positions(), target), rel=1e-5)
    assert abs(without - value) > 1e-3 * value  # the layers' contact changes the run


@pytest.mark.parametrize("name", ["initial_velocities", "k_shear"])
def test_self_collision_gradients_match_finite_differences(name):
    scene, velocities = folded_scene()
    target = scene.cloth.positions + np.array([0.02, 0.0, 0.01])
    loss = wc.diff.PositionLoss(target)
    run = {"duration": 0.04, "dt": DT, "device": "cpu", "self_collision": True, "self_collision_friction": 0.3,
           "self_collision_triangles": False}
    _, grads = wc.diff.value_and_grad(scene, loss, name, initial_velocities=velocities, **run)
    direction = np.random.default_rng(2).normal(size=velocities.shape)

    def loss_at(h):
        if name == "k_shear":
            changed, _ = folded_scene()
            fields = {f: getattr(changed.cloth.material, f) for f in wc.diff.MATERIAL_FIELDS}
            changed.cloth.material = wc.Material(**{**fields, "k_shear": fields["k_shear"] + h})
            return wc.diff.value_and_grad(changed, loss, "density", initial_velocities=velocities, **run)[0]
        return wc.diff.value_and_grad(scene, loss, "density", initial_velocities=velocities + h * direction,
                                      **run)[0]

    analytic = float(np.sum(grads[name] * direction)) if name == "initial_velocities" else grads[name]
    assert analytic != 0.0
    assert central_difference(loss_at, 1e-3) == pytest.approx(analytic, rel=1e-2)


def test_checkpointing_with_grippers_and_colliders_changes_nothing():
    scene = lifted_scene(open_at=0.03)
    # A ball poking 0.5 mm through the table under particle 5.
    scene.add_collider(Sphere(center=scene.cloth.positions[5] - [0.0, 0.0, 0.0505], radius=0.05, friction=0.5))
    loss = wc.diff.PositionLoss(scene.cloth.positions + 0.01, times=[0.02, 0.05])
    run = {"duration": 0.05, "dt": DT, "device": "cpu"}
    names = ["gripper_waypoints", "collider_friction", "density", "initial_positions"]
    value, grads = wc.diff.value_and_grad(scene, loss, names, **run)
    for every in (7, 20):
        again, again_grads = wc.diff.value_and_grad(scene, loss, names, checkpoint_every=every, **run)
        assert again == value
        assert np.array_equal(again_grads["gripper_waypoints"][0], grads["gripper_waypoints"][0])
        for name in names[1:]:
            assert np.array_equal(again_grads[name], grads[name]), (every, name)


@pytest.mark.parametrize("change, words", [
    (lambda s: ("collider_friction", {}), ["collider_friction", "no collider"]),
    (lambda s: ("gripper_waypoints", {"gripper_waypoints": [np.zeros((2, 3))]}), ["gripper_waypoints[0]", "rows"]),
    (lambda s: ("density", {"gripper_waypoints": np.zeros((2, 3))}), ["gripper_waypoints", "list"]),
    (lambda s: ("density", {"dt": 0.05, "duration": 0.1}), ["dt", "frame"]),
])
def test_bad_contact_input_is_named(change, words):
    scene = lifted_scene()
    name, options = change(scene)
    run = {"duration": 0.05, "dt": DT, "device": "cpu", **options}
    with pytest.raises(wc.ConfigurationError) as error:
        wc.diff.value_and_grad(scene, wc.diff.PositionLoss(scene.cloth.positions), name, **run)
    assert all(word in str(error.value) for word in words), str(error.value)


def test_memory_estimate_counts_the_contact_rows(monkeypatch):
    from warp_cloth.diff import problem as diff_problem

    scene, velocities = folded_scene()
    scene.add_collider(Sphere(center=(0.0, 0.0, -1.0), radius=0.1))
    scene.add_collider(Box(center=(0.0, 0.0, -1.0), half_extents=(0.1, 0.1, 0.1)))
    held = []
    original = diff_problem.StepArrays.__init__

    def counting(self, *args):
        original(self, *args)
        if args[3]:
            held.append(self.rows.capacity + self.rows.grad.capacity + self.counts.capacity)

    monkeypatch.setattr(diff_problem.StepArrays, "__init__", counting)
    run = {"duration": 0.01, "dt": DT, "self_collision": True, "self_collision_iterations": 2}
    wc.diff.value_and_grad(scene, wc.diff.PositionLoss(scene.cloth.positions), "density", device="cpu",
                           initial_velocities=velocities, **run)
    estimate = wc.diff.memory_estimate(scene, **run)
    assert held == [estimate["bytes_per_step"]] * 10
    n = scene.cloth.particle_count  # 5 rows, 4 per self-contact pass, 2 per collider, with gradients; counts
    assert estimate["bytes_per_step"] == (5 + 2 * 4 + 2 * 2) * n * 24 + 2 * n * 4


def test_the_gpus_strain_limit_path_gives_the_same_gripper_gradients(monkeypatch):
    from warp_cloth.diff import problem as diff_problem

    scene = lifted_scene(open_at=0.06)
    scene.pin([3, 11])  # the far side held: the lift stretches the cloth to its limit
    loss = wc.diff.PositionLoss(scene.cloth.positions + 0.01)
    run = {"duration": 0.08, "dt": DT, "device": "cpu"}
    names = ["gripper_waypoints", "density"]
    serial_value, serial = wc.diff.value_and_grad(scene, loss, names, **run)
    assert wc.diff.value_and_grad(scene, loss, "density", strain_limit=None, **run)[0] != pytest.approx(
        serial_value, rel=1e-3)  # the strain limiter is active
    # One launch per colour and sweep (the GPU's way), each with the phase's inverse masses.
    monkeypatch.setattr(diff_problem.Problem, "serial_strain_limit", property(lambda self: False, lambda self, v: None),
                        raising=False)
    value, grads = wc.diff.value_and_grad(scene, loss, names, **run)
    assert value == pytest.approx(serial_value, rel=1e-6)
    np.testing.assert_allclose(grads["gripper_waypoints"][0], serial["gripper_waypoints"][0], rtol=1e-4, atol=1e-9)
    assert grads["density"] == pytest.approx(serial["density"], rel=1e-4)
