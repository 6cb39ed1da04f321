"""Colliders: no obstacle entered (spheres, boxes, capsules, meshes, arm links), friction angles, moving
colliders whose pose is run state, scene files and USD."""

import dataclasses

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth import colliders
from warp_cloth.poses import rotation_vector

FREE_AIR = dataclasses.replace(wc.materials.SEED_TABLE_I, air_damping=0.0)


FREE_AIR = dataclasses.replace(wc.materials.SEED_TABLE_I, air_damping=0.0)


def test_cloth_drapes_over_a_sphere_without_entering_it(device):
    sphere = colliders.Sphere(center=(0.0, 0.0, 0.3), radius=0.1, friction=0.5)
    cloth = wc.Cloth.grid(nx=15, ny=15, spacing=0.025, origin=(-0.175, -0.175, 0.45), plane="xy")
    scene = wc.Scene(cloth, ground=True, colliders=[sphere])
    sim = wc.Simulator(scene, dt=1.0e-3, device=device)
    result = sim.run(1.2, fps=30, keep_frames=True)
    radius = 0.5 * cloth.material.thickness
    for frame in result.positions:
        assert sphere.signed_distance(frame).min() >= radius - 1e-4
    x = result.positions[-1]
    centre = 7 * 15 + 7
    assert abs(x[centre, 2] - (0.4 + radius)) < 2e-3  # the middle rests on the top of the sphere
    assert x[:, 2].min() < 0.3  # and the rest hangs down around it


def test_cloth_hangs_over_the_table_edge_and_stays_out_of_the_box(device):
    table = colliders.Box(center=(0.0, 0.0, 0.35), half_extents=(0.3, 0.3, 0.35), friction=0.6)
    assert table.top == pytest.approx(0.7)
    cloth = wc.Cloth.grid(nx=12, ny=6, spacing=0.03, origin=(0.15, -0.075, 0.72), plane="xy")
    scene = wc.Scene(cloth, table=table)
    assert scene.colliders == [table]
    sim = wc.Simulator(scene, dt=1.0e-3, device=device)
    result = sim.run(1.5, fps=30, keep_frames=True)
    radius = 0.5 * cloth.material.thickness
    for frame in result.positions:
        assert table.signed_distance(frame).min() >= radius - 1e-4
    x = result.positions[-1]
    on_table = x[:, 0] < 0.28
    assert np.abs(x[on_table, 2] - (0.7 + radius)).max() < 2e-3
    assert x[:, 2].min() < 0.6  # the part past the edge hangs down


@pytest.mark.parametrize(("slope_degrees", "slides"), [(20.0, False), (35.0, True)])
def test_cloth_on_a_tilted_box_slides_only_past_the_friction_angle(device, slope_degrees, slides):
    mu = 0.5  # friction angle atan(0.5) = 26.6 degrees
    theta = np.deg2rad(slope_degrees)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(theta), -np.sin(theta)], [0.0, np.sin(theta), np.cos(theta)]])
    box = colliders.Box(center=(0.0, 0.0, 0.0), half_extents=(0.3, 0.6, 0.05), rotation=rotation, friction=mu)
    cloth = wc.Cloth.grid(nx=5, ny=5, spacing=0.02, origin=(-0.04, -0.04, 0.0), plane="xy", material=FREE_AIR)
    radius = 0.5 * FREE_AIR.thickness
    on_slope = (cloth.positions + [0.0, 0.0, 0.05 + radius]) @ rotation.T
    downhill = rotation @ np.array([0.0, -1.0, 0.0])
    scene = wc.Scene(cloth, colliders=[box])
    sim = wc.Simulator(scene, dt=1.0e-3, device=device)
    sim.set_positions(on_slope)
    duration = 0.5
    sim.run(duration, fps=30)
    travelled = float((sim.positions() - on_slope).mean(axis=0) @ downhill)
    if slides:
        expected = 0.5 * 9.81 * (np.sin(theta) - mu * np.cos(theta)) * duration**2
        assert travelled == pytest.approx(expected, rel=0.1)
    else:
        assert abs(travelled) < 1e-3
    assert box.signed_distance(sim.positions()).min() >= radius - 1e-4


def test_a_moving_capsule_pushes_a_hanging_cloth_without_entering_it(device):
    # A bar sweeping through a cloth pinned along its top edge, at 0.3 m/s along +y.
    def sweep(t):
        pose = np.eye(4)
        pose[1, 3] = -0.1 + 0.3 * t
        return pose

    bar = colliders.Capsule((-0.3, 0.0, 0.85), (0.3, 0.0, 0.85), radius=0.02, trajectory=sweep, friction=0.2)
    cloth = wc.Cloth.grid(nx=9, ny=7, spacing=0.03, origin=(-0.12, 0.0, 1.0), plane="xz")
    scene = wc.Scene(cloth, colliders=[bar])
    scene.pin(range(9))
    sim = wc.Simulator(scene, dt=1.0e-3, device=device)
    fps = 30
    result = sim.run(0.6, fps=fps, keep_frames=True)
    radius = 0.5 * cloth.material.thickness
    for k, frame in enumerate(result.positions):
        assert bar.signed_distance(frame, k / fps).min() >= radius - 2e-4
    assert result.positions[-1][:, 1].max() > 0.05  # it was pushed along


def test_cloth_drapes_over_a_triangle_mesh(device):
    import trimesh

    ball = colliders.Mesh(trimesh.creation.icosphere(subdivisions=2, radius=0.1), pose=np.eye(4), friction=0.5)
    cloth = wc.Cloth.grid(nx=10, ny=10, spacing=0.03, origin=(-0.135, -0.135, 0.15), plane="xy")
    sim = wc.Simulator(wc.Scene(cloth, colliders=[ball], ground=True, ground_height=-0.1), dt=1.0e-3, device=device)
    sim.run(0.8, fps=30)
    x = sim.positions()
    # The faceted sphere's flat faces lie inside the true sphere: test against the mesh itself.
    assert ball.signed_distance(x).min() >= 0.0
    assert x[:, 2].max() < 0.11  # it came down onto the ball...
    assert x[:, 2].max() > 0.09  # ...and rests on it


def test_robot_link_capsules_follow_the_arm():
    cloth = wc.garments.towel(0.4, 0.3, 0.05)
    task = wc.tasks.Hang(cloth, height=0.3)
    gripper = task.scene.grippers[0]
    links = colliders.robot_links(gripper, radius=0.04)
    assert len(links) >= 3
    for t in (0.0, 0.4):
        frames = gripper.arm.frames(gripper.trajectory.q(t))
        origins = [f[:3, 3] for f in frames]
        for link in links:
            pose = link.pose_at(t)
            ends = pose[:3, 3] + np.outer([-1.0, 1.0], pose[:3, 2] * link.half_length)
            assert min(np.linalg.norm(origins - ends[0], axis=1)) < 1e-9
            assert min(np.linalg.norm(origins - ends[1], axis=1)) < 1e-9


def test_rotation_vector_of_a_known_turn():
    angle = 0.3
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(rotation_vector(rotation), [0.0, 0.0, angle], atol=1e-12)


@pytest.mark.parametrize(("make", "message"), [
    (lambda: colliders.Sphere((0, 0, 0), -1.0), "radius"),
    (lambda: colliders.Box((0, 0, 0), (0.1, 0.0, 0.1)), "half_extents"),
    (lambda: colliders.Box((0, 0, 0), (0.1, 0.1, 0.1), rotation=np.ones((3, 3))), "rotation"),
    (lambda: colliders.Capsule((0, 0, 0), (0, 0, 0), 0.1), "same point"),
    (lambda: colliders.Sphere((0, 0, 0), 0.1, friction=0.5, static_friction=0.2), "static_friction"),
    (lambda: colliders.Sphere((0, 0, 0), 0.1, trajectory=lambda t: np.eye(3)), "4x4"),
    (lambda: colliders.Mesh("/no/such/file.obj"), "does not exist"),
    (lambda: wc.Scene(wc.Cloth.grid(nx=2, ny=2, spacing=0.1)).add_collider("table"), "add_collider"),
    (lambda: wc.Simulator(wc.Scene(wc.Cloth.grid(nx=2, ny=2, spacing=0.1)), device="cpu", self_collision=True,
                          collision_thickness=-1.0), "collision_thickness"),
])
def test_bad_collision_input_is_refused_clearly(make, message):
    with pytest.raises(wc.ConfigurationError, match=message):
        make()


def test_a_scene_file_describes_colliders_and_self_collision(tmp_path):
    from warp_cloth.scenefile import load_scene_file

    drape = load_scene_file("drape")
    assert [c.name for c in drape.scene.colliders] == ["table", "ball"]
    assert drape.solver["self_collision"] is True
    assert load_scene_file("fold").solver["self_collision"] is True
    path = tmp_path / "bad.toml"
    path.write_text("[cloth]\nkind = 'towel'\n[[colliders]]\nkind = 'cone'\n")
    with pytest.raises(wc.ConfigurationError, match="kind must be one of"):
        load_scene_file(path)
    path.write_text("[cloth]\nkind = 'towel'\n[[colliders]]\nkind = 'sphere'\ncenter = [0, 0, 0]\nradius = 1\n"
                    "size = 2\n")
    with pytest.raises(wc.ConfigurationError, match=r"unknown key\(s\) \['size'\]"):
        load_scene_file(path)


def test_a_task_on_a_box_table_lifts_the_towel_off_it(device):
    towel = wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)
    task = wc.tasks.Hang(towel, height=0.5, table="box")
    table = task.scene.table
    assert isinstance(table, colliders.Box) and not task.scene.ground
    assert table.top == pytest.approx(task.table_height)
    result = task.run(device=device, dt=1e-3)
    assert result.metrics["cleared_table"] is True
    with pytest.raises(wc.ConfigurationError, match="table must be"):
        wc.tasks.Hang(towel, table="desk")


def test_usd_holds_the_colliders_and_a_moving_ones_poses(device, tmp_path):
    from pxr import Usd, UsdGeom

    def rise(t):
        pose = np.eye(4)
        pose[2, 3] = 0.1 * t
        return pose

    cloth = wc.Cloth.grid(nx=3, ny=3, spacing=0.05, origin=(0, 0, 0.5), plane="xy")
    box = colliders.Box((0.0, 0.0, 0.2), (0.2, 0.1, 0.05), name="table")
    ball = colliders.Sphere((0.0, 0.0, 0.0), 0.05, trajectory=rise, name="ball")
    sim = wc.Simulator(wc.Scene(cloth, table=box, colliders=[ball]), device=device)
    path = tmp_path / "scene.usda"
    sim.run(0.2, fps=10, usd=path)
    stage = Usd.Stage.Open(str(path))
    cube = UsdGeom.Cube(stage.GetPrimAtPath("/World/colliders/table"))
    matrix = np.asarray(cube.ComputeLocalToWorldTransform(0)).T
    np.testing.assert_allclose(np.diag(matrix)[:3], [0.2, 0.1, 0.05])  # unit cube scaled to the half extents
    sphere = UsdGeom.Sphere(stage.GetPrimAtPath("/World/colliders/ball"))
    assert sphere.GetRadiusAttr().Get() == pytest.approx(0.05)
    heights = [np.asarray(sphere.ComputeLocalToWorldTransform(k)).T[2, 3] for k in range(3)]
    np.testing.assert_allclose(heights, [0.0, 0.01, 0.02], atol=1e-9)


def _cuda_devices():
    import warp as wp

    return list(wp.get_cuda_devices()) if wp.is_cuda_available() else []


def _drape_scene():
    cloth = wc.Cloth.grid(nx=12, ny=12, spacing=0.02, origin=(-0.11, -0.11, 0.3), plane="xy")
    moving = colliders.Capsule((-0.3, 0.0, 0.0), (0.3, 0.0, 0.0), 0.02, name="bar",
                               trajectory=lambda t: np.array([[1, 0, 0, 0], [0, 1, 0, 0.05 * t], [0, 0, 1, 0.1],
                                                              [0, 0, 0, 1.0]]))
    return wc.Scene(cloth, ground=True, colliders=[colliders.Sphere((0.0, 0.0, 0.15), 0.06), moving])


@pytest.mark.cuda
def test_cuda_collisions_match_the_cpu_and_graphs_match_plain_launches():
    devices = _cuda_devices()
    assert devices, "no CUDA device: run the cuda tests on a GPU machine"
    scene = _drape_scene()
    final = {}
    for device, graph in (("cpu", False), (devices[0], True), (devices[0], False)):
        sim = wc.Simulator(scene, dt=1e-3, device=device, self_collision=True, cuda_graph=graph)
        result = sim.run(0.5, fps=30, keep_frames=True)
        for k, frame in enumerate(result.positions):
            for collider in scene.colliders:
                assert collider.signed_distance(frame, k / 30).min() >= 0.5 * scene.cloth.material.thickness - 2e-4
        final[(str(device), graph)] = sim.positions()
    cpu = final[("cpu", False)]
    for key, x in final.items():
        # Contact sums are atomic on the GPU (their order varies), so agreement is to a tolerance.
        np.testing.assert_allclose(x, cpu, atol=2e-3, err_msg=str(key))


@pytest.mark.parametrize("integrator", ["symplectic_euler", "explicit_euler", "rk4", "implicit_euler", "xpbd"])
def test_every_integrator_keeps_contacts(device, integrator):
    sphere = colliders.Sphere(center=(0.0, 0.0, 0.3), radius=0.06)
    cloth = wc.Cloth.grid(nx=8, ny=8, spacing=0.025, origin=(-0.0875, -0.0875, 0.38), plane="xy")
    scene = wc.Scene(cloth, ground=True, colliders=[sphere]).pin([0])
    dt = 2e-4 if integrator == "explicit_euler" else 1e-3
    sim = wc.Simulator(scene, integrator=integrator, dt=dt, device=device, self_collision=True,
                       force=integrator == "explicit_euler")
    result = sim.run(0.4, fps=30, keep_frames=True)
    for frame in result.positions:
        assert np.all(np.isfinite(frame))
        assert sphere.signed_distance(frame).min() >= 0.5 * cloth.material.thickness - 1e-4
    assert np.array_equal(sim.positions()[0], cloth.positions[0])
    assert sim.positions()[:, 2].min() < 0.3  # it fell past the ball's centre around it


def test_a_task_can_make_its_arms_colliders(device):
    task = wc.tasks.Hang(TOWEL_FOR_ARMS, height=0.3, arm_colliders=True)
    links = [c for c in task.scene.colliders if isinstance(c, colliders.Capsule)]
    assert len(links) >= 3 and all(link.moving for link in links)
    sim = wc.Simulator(task.scene, device=device, dt=1e-3)
    sim.set_positions(task.start_positions)
    result = sim.run(0.5, fps=30, keep_frames=True)
    assert result.metrics["max_strain"] < 0.2
    assert sim.positions()[:, 2].max() > task.table_height + 0.2  # the arm did lift it
    for k, frame in enumerate(result.positions):
        for link in links:
            assert link.signed_distance(frame, k / 30).min() >= 0.5 * TOWEL_FOR_ARMS.material.thickness - 2e-4


TOWEL_FOR_ARMS = wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)


def test_auto_steps_keep_contact_discrete_steps_within_half_a_thickness(device):
    cloth = wc.Cloth.grid(nx=6, ny=6, spacing=0.05, origin=(-0.125, -0.125, 0.5), plane="xy")
    ball = colliders.Sphere((0.0, 0.0, 0.3), 0.1)
    bare = wc.Simulator(wc.Scene(cloth), integrator="xpbd", dt="auto", device=device)
    with_ball = wc.Simulator(wc.Scene(cloth, colliders=[ball]), integrator="xpbd", dt="auto", device=device)
    assert bare.dt > 0.5 * cloth.material.thickness  # XPBD alone takes 10x the symplectic estimate
    assert with_ball.dt == pytest.approx(0.5 * cloth.material.thickness / 1.0)
    result = with_ball.run(1.0, keep_frames=True)
    assert all(ball.signed_distance(frame).min() >= 0.5 * cloth.material.thickness - 1e-4
               for frame in result.positions)


def test_a_moving_colliders_pose_is_run_state_and_the_model_stays_as_built(device):
    # A capsule that slides and turns: its pose lives in the State (advanced every substep from the
    # frame's twist), its twist in the Control, and the Model's collider arrays never change.
    def slide_and_turn(t):
        pose = np.eye(4)
        c, s = np.cos(0.8 * t), np.sin(0.8 * t)
        pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        pose[:3, 3] = (0.2 * t, 0.0, 0.85)
        return pose

    bar = colliders.Capsule((-0.3, 0.0, 0.0), (0.3, 0.0, 0.0), radius=0.02, trajectory=slide_and_turn)
    cloth = wc.Cloth.grid(nx=6, ny=5, spacing=0.03, origin=(-0.075, 0.05, 1.0), plane="xz")
    sim = wc.Simulator(wc.Scene(cloth, colliders=[bar]).pin(range(6)), dt=1e-3, device=device)
    model = sim.model
    assert not hasattr(model.colliders, "pose")
    before = {name: getattr(model.colliders, name).numpy().copy() for name in ("kind", "size", "friction")}
    sim.run(0.5, fps=20)
    for name, values in before.items():
        np.testing.assert_array_equal(getattr(model.colliders, name).numpy(), values)
    pose = sim.state.collider_pose.numpy()[0]
    expected = slide_and_turn(sim.time)
    np.testing.assert_allclose(pose[:3], expected[:3, 3], atol=1e-5)
    angle = 2.0 * np.arctan2(pose[5], pose[6])  # a turn about z: quaternion (0, 0, sin a/2, cos a/2)
    assert angle == pytest.approx(0.8 * sim.time, abs=1e-4)
    np.testing.assert_allclose(sim.control.collider_linear_velocity.numpy()[0], [0.2, 0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(sim.control.collider_angular_velocity.numpy()[0], [0.0, 0.0, 0.8], atol=1e-4)
