"""A UR5 gripper lifts a towel by a corner: held particles follow the tool, released ones fall."""

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.robots import JointTrajectory, Line

TABLE = 0.7


def _lifting_scene(close_radius=0.02, open_at=1.3):
    towel = wc.garments.towel(0.3, 0.3, 0.05, material=wc.materials.SEED_TABLE_I,
                              origin=(0.0, 0.0, TABLE + 0.001))
    scene = wc.Scene(towel, ground=True, ground_height=TABLE, ground_friction=0.5)
    base = np.eye(4)
    base[:3, 3] = [0.15, -0.45, TABLE]
    tool = np.eye(4)
    tool[2, 3] = 0.1  # a 10 cm gripper
    arm = wc.robots.UR5(base=base, tool=tool)
    corner = towel.positions[towel.points["bottom_right"]].astype(np.float64)
    q0 = arm.ik(wc.tasks.down_pose(corner), q0=np.array([0.0, -1.2, 1.6, -2.0, -1.57, 0.0]))
    trajectory = JointTrajectory.from_path(arm, q0, [Line(tuple(corner + [0.0, 0.0, 0.6]), speed=0.6)])
    gripper = wc.Gripper(arm, trajectory, close_at=0.0, open_at=open_at, radius=close_radius)
    scene.add_gripper(gripper)
    return scene, gripper, trajectory


def test_held_particles_follow_the_tool_and_released_ones_fall(device):
    scene, gripper, trajectory = _lifting_scene()
    assert trajectory.duration >= 1.0  # 0.6 m at 0.6 m/s, or slower if a joint limits it
    dt, fps = 1e-3, 30
    sim = wc.Simulator(scene, dt=dt, strain_limit=0.1, device=device)
    result = sim.run(duration=1.6, fps=fps, keep_frames=True)
    corner = scene.cloth.points["bottom_right"]
    frame_times = [round(k / (fps * dt)) * dt for k in range(len(result.positions))]  # the substep nearest k/fps
    held_times = [t for t in frame_times if t < 1.3 - 0.5 * dt]
    assert len(held_times) > 30
    # at every frame while held, the corner sits at its grasp offset in the tool frame
    offsets = gripper.tool_pose(0.0)[:3, :3].T @ (scene.cloth.positions[corner] - gripper.tool_pose(0.0)[:3, 3])
    for k, t in enumerate(held_times):
        pose = gripper.tool_pose(t)
        expected = pose[:3, :3] @ offsets + pose[:3, 3]
        np.testing.assert_allclose(result.positions[k][corner], expected, atol=1e-5)
    lifted = result.positions[len(held_times) - 1]
    assert lifted[corner, 2] > TABLE + 0.55
    assert lifted[:, 2].min() > TABLE + 0.005  # the whole towel cleared the table
    # released at 1.3 s while at rest: it falls freely, g t^2 / 2 over the next 0.3 s
    drop = lifted[corner, 2] - result.positions[-1][corner, 2]
    falling_time = 1.6 - held_times[-1] - 1 / fps
    assert drop == pytest.approx(0.5 * 9.81 * falling_time**2, rel=0.3)
    state = sim.gripper_states[0][0]
    assert state.held.size == 0 and state.released and np.all(sim.control.inv_mass.numpy() > 0)
    with pytest.raises(AttributeError, match=r"sim\.gripper_states\[world\]\[k\]"):
        gripper.held  # noqa: B018  (the run state is the Simulator's, not the description's)


def test_a_gripper_that_closes_on_nothing_says_how_far_the_cloth_is(device):
    scene, gripper, _ = _lifting_scene()
    gripper.radius = 1e-4
    gripper.trajectory = JointTrajectory(gripper.trajectory.times, gripper.trajectory.joint_values)
    scene.cloth.positions[scene.cloth.points["bottom_right"]] += np.float32(0.01)  # move the corner away
    sim = wc.Simulator(scene, dt=1e-3, device=device)
    with pytest.raises(ValueError, match="closes on no particle: the nearest is"):
        sim.run(duration=0.1, fps=30)


def test_gripper_arguments_are_checked():
    scene, gripper, trajectory = _lifting_scene()
    with pytest.raises(ValueError, match="open_at"):
        wc.Gripper(gripper.arm, trajectory, close_at=1.0, open_at=0.5)
    with pytest.raises(ValueError, match="KinematicChain"):
        wc.Gripper("ur5", trajectory)
    with pytest.raises(ValueError, match="Gripper"):
        scene.add_gripper("gripper")


def test_the_arm_is_written_to_usd_as_capsules_that_follow_its_joints(device, tmp_path):
    from pxr import Usd, UsdGeom

    scene, gripper, _ = _lifting_scene()
    path = tmp_path / "lift.usd"
    sim = wc.Simulator(scene, dt=1e-3, strain_limit=0.1, device=device)
    sim.run(duration=0.5, fps=10, usd=path)
    stage = Usd.Stage.Open(str(path))
    links = [p for p in stage.GetPrimAtPath("/World/UR5").GetChildren() if p.IsA(UsdGeom.Capsule)]
    assert len(links) >= 4  # the UR5's links between joint origins more than 1 mm apart
    frames = gripper.arm.frames(gripper.trajectory.q(sim.time))
    origins = [f[:3, 3] for f in frames]
    last = 5
    for prim in links:
        capsule = UsdGeom.Capsule(prim)
        assert len(UsdGeom.Xformable(prim).GetOrderedXformOps()[0].GetTimeSamples()) == last + 1
        matrix = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(last)).T
        half = 0.5 * capsule.GetHeightAttr().Get()
        ends = [(matrix @ np.array([0, 0, s * half, 1.0]))[:3] for s in (-1, 1)]
        # each capsule's ends sit on two joint origins of the arm at the last frame
        for end in ends:
            assert min(np.linalg.norm(end - o) for o in origins) < 1e-6
