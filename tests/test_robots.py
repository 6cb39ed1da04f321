"""Kinematic chains: FK against an independent DH product, Jacobian, IK round trips, bad input."""

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.robots import Joint, KinematicChain, KinematicsError, rpy_pose
from warp_cloth.robots.models import UR5_DH


def _dh_product(q, table):
    """Standard DH written out independently: Rz(theta) Tz(d) Tx(a) Rx(alpha) per row."""
    pose = np.eye(4)
    for (a, alpha, d, offset), angle in zip(table, q, strict=True):
        theta = angle + offset
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        pose = pose @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                                [0, sa, ca, d], [0, 0, 0, 1]])
    return pose


def test_ur5_forward_kinematics_matches_the_dh_product_and_the_zero_pose():
    arm = wc.robots.UR5()
    rng = np.random.default_rng(0)
    for q in rng.uniform(-np.pi, np.pi, (100, 6)):
        np.testing.assert_allclose(arm.fk(q), _dh_product(q, UR5_DH), atol=1e-9)
    # at q = 0 the flange sits at (a2 + a3, -(d4 + d6), d1 - d5)
    np.testing.assert_allclose(arm.fk(np.zeros(6))[:3, 3], [-0.81725, -0.19145, 0.089159 - 0.09465], atol=1e-9)


def test_base_and_tool_transforms_place_the_arm():
    base = np.eye(4)
    base[:3, 3] = [1.0, 2.0, 0.5]
    base[:3, :3] = [[-1, 0, 0], [0, -1, 0], [0, 0, 1]]  # facing the other way across a table
    tool = np.eye(4)
    tool[2, 3] = 0.15  # a 15 cm gripper along the flange z axis
    arm = wc.robots.UR5(base=base, tool=tool)
    q = np.array([0.3, -1.0, 1.2, -0.4, 0.8, 0.1])
    np.testing.assert_allclose(arm.fk(q), base @ _dh_product(q, UR5_DH), atol=1e-12)
    np.testing.assert_allclose(arm.tool_pose(q), base @ _dh_product(q, UR5_DH) @ tool, atol=1e-12)


@pytest.mark.parametrize("make", [wc.robots.UR5, wc.robots.RVM1])
def test_jacobian_matches_finite_differences(make):
    arm = make()
    rng = np.random.default_rng(1)
    q = rng.uniform(arm.lower * 0.5, arm.upper * 0.5)
    jac = arm.jacobian(q)
    eps = 1e-6
    for k in range(arm.dof):
        dq = np.zeros(arm.dof)
        dq[k] = eps
        plus, minus = arm.tool_pose(q + dq), arm.tool_pose(q - dq)
        np.testing.assert_allclose(jac[:3, k], (plus[:3, 3] - minus[:3, 3]) / (2 * eps), atol=1e-6)
        omega = plus[:3, :3] @ minus[:3, :3].T  # ~ I + [w] 2 eps
        np.testing.assert_allclose(jac[3:, k], np.array([omega[2, 1], omega[0, 2], omega[1, 0]]) / (2 * eps),
                                   atol=1e-6)


def test_ik_round_trip_reaches_50_random_poses():
    arm = wc.robots.UR5()
    rng = np.random.default_rng(2)
    for _ in range(50):
        q_true = rng.uniform(-np.pi, np.pi, 6)
        target = arm.tool_pose(q_true)
        q = arm.ik(target)
        reached = arm.tool_pose(q)
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 1e-3
        cos = (np.trace(reached[:3, :3].T @ target[:3, :3]) - 1) / 2
        assert np.arccos(np.clip(cos, -1, 1)) < 0.01
        assert np.all(q >= arm.lower) and np.all(q <= arm.upper)


def test_position_ik_respects_the_rvm1_limits():
    arm = wc.robots.RVM1()
    rng = np.random.default_rng(3)
    for _ in range(20):
        q_true = rng.uniform(arm.lower, arm.upper)
        goal = arm.tool_pose(q_true)[:3, 3]
        q = arm.ik(goal)
        assert np.linalg.norm(arm.tool_pose(q)[:3, 3] - goal) < 1e-3
        assert np.all(q >= arm.lower - 1e-12) and np.all(q <= arm.upper + 1e-12)


def test_an_unreachable_target_says_how_far_off_it_is():
    arm = wc.robots.UR5()
    reach = 0.425 + 0.39225 + 0.09465 + 0.0823 + 0.11
    with pytest.raises(wc.UnreachableTarget, match="m away") as info:
        arm.ik(np.array([2.0, 0.0, 0.3]), restarts=3)
    assert info.value.position_error > 2.0 - reach - 0.1
    assert info.value.best_q.shape == (6,)


def test_urdf_style_joints():
    # a revolute joint 0.5 m up the z axis turning about z, then a link 0.3 m along x (URDF origins)
    joints = [
        Joint("revolute", (0, 0, 1), rpy_pose((0, 0, 0.5), (0, 0, 0)), np.eye(4), -np.pi, np.pi, 1.0, "yaw"),
        Joint("prismatic", (1, 0, 0), rpy_pose((0.3, 0, 0), (0, 0, 0)), np.eye(4), 0.0, 0.2, 0.5, "slide"),
    ]
    chain = KinematicChain(joints)
    np.testing.assert_allclose(chain.fk([np.pi / 2, 0.1])[:3, 3], [0.0, 0.4, 0.5], atol=1e-12)
    np.testing.assert_allclose(rpy_pose((0, 0, 0), (0, 0, np.pi / 2))[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
                               atol=1e-12)


@pytest.mark.parametrize(("make", "message"), [
    (lambda: Joint("ball", (0, 0, 1), np.eye(4), np.eye(4), -1, 1, 1), "unknown joint type"),
    (lambda: KinematicChain.from_dh(np.zeros((3, 3))), "shape"),
    (lambda: wc.robots.UR5().ik(np.array([np.nan, 0, 0])), "NaN"),
    (lambda: wc.robots.UR5().fk(np.zeros(5)), "shape"),
    (lambda: wc.robots.UR5().ik(np.zeros((2, 2))), "4x4 pose or a position"),
])
def test_bad_kinematic_input_raises_a_clear_error(make, message):
    with pytest.raises(KinematicsError, match=message):
        make()


def test_a_cartesian_path_becomes_a_joint_trajectory_within_the_speed_limits():
    from warp_cloth.robots import Arc, JointTrajectory, Line

    arm = wc.robots.UR5()
    q0 = np.array([0.0, -1.5, 1.5, -1.57, -1.57, 0.0])
    start = arm.tool_pose(q0)[:3, 3]
    lift = start + [0.0, 0.0, 0.2]
    arc_end = lift + [0.2, 0.2, 0.0]
    path = [Line(tuple(lift), speed=0.5), Arc(tuple(lift + [0.2, 0.0, 0.0]), tuple(arc_end), speed=0.5),
            Line(tuple(arc_end + [0.0, 0.0, -0.1]), speed=5.0)]  # too fast for the joints: slowed down
    trajectory = JointTrajectory.from_path(arm, q0, path)
    speeds = np.abs(trajectory.joint_speeds())
    assert np.all(speeds <= arm.velocity_limits * (1 + 1e-9))
    np.testing.assert_allclose(arm.tool_pose(trajectory.q(trajectory.duration))[:3, 3], arc_end + [0, 0, -0.1],
                               atol=1e-3)
    np.testing.assert_allclose(arm.tool_pose(trajectory.q(0.0)), arm.tool_pose(q0), atol=1e-12)
    # orientation is held along the path
    for t in np.linspace(0, trajectory.duration, 7):
        np.testing.assert_allclose(arm.tool_pose(trajectory.q(t))[:3, :3], arm.tool_pose(q0)[:3, :3], atol=0.02)
    # the first line takes its nominal time at 0.5 m/s; the arc (quarter circle of radius 0.2) too
    nominal = 0.2 / 0.5 + (0.5 * np.pi * 0.2) / 0.5
    assert trajectory.duration > nominal
    mid = trajectory.q(0.2)  # halfway up the first line
    np.testing.assert_allclose(arm.tool_pose(mid)[:3, 3], start + [0, 0, 0.1], atol=2e-3)


def test_bad_paths_are_rejected():
    from warp_cloth.robots import Arc, JointTrajectory, Line

    arm = wc.robots.UR5()
    q0 = np.array([0.0, -1.5, 1.5, -1.57, -1.57, 0.0])
    start = arm.tool_pose(q0)[:3, 3]
    with pytest.raises(KinematicsError, match="speed"):
        JointTrajectory.from_path(arm, q0, [Line(tuple(start + 0.1), speed=0.0)])
    with pytest.raises(KinematicsError, match="as far from its centre"):
        JointTrajectory.from_path(arm, q0, [Arc(tuple(start + [0.1, 0, 0]), tuple(start + [0.5, 0, 0]), 0.5)])
    with pytest.raises(wc.UnreachableTarget):
        JointTrajectory.from_path(arm, q0, [Line(tuple(start + [3.0, 0, 0]), speed=0.5)])


UR5_LIKE_URDF = """<robot name="two_link">
  <link name="base"/><link name="upper"/><link name="fore"/><link name="flange"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" velocity="2.0" effort="1"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="upper"/><child link="fore"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <parent link="fore"/><child link="flange"/>
    <origin xyz="0.3 0 0" rpy="0 0 1.5707963267948966"/>
  </joint>
</robot>"""


def test_a_urdf_chain_loads_with_its_limits_and_fixed_tool(tmp_path):
    from warp_cloth.robots import load_urdf

    path = tmp_path / "arm.urdf"
    path.write_text(UR5_LIKE_URDF)
    arm = load_urdf(path)
    assert arm.dof == 2 and arm.name == "two_link"
    assert arm.upper[0] == 3.0 and arm.velocity_limits[0] == 2.0 and arm.upper[1] == np.inf
    # shoulder turns about +y: at q = (pi/2, 0) the arm points straight down from z = 0.1
    np.testing.assert_allclose(arm.tool_pose([np.pi / 2, 0.0])[:3, 3], [0.0, 0.0, 0.1 - 0.7], atol=1e-12)
    np.testing.assert_allclose(arm.tool_pose([0.0, 0.0])[:3, 3], [0.7, 0.0, 0.1], atol=1e-12)
    q = arm.ik(np.array([0.3, 0.0, 0.5]))
    np.testing.assert_allclose(arm.tool_pose(q)[:3, 3], [0.3, 0.0, 0.5], atol=1e-3)


@pytest.mark.parametrize(("text", "message"), [
    ("<robot><joint name='j' type='ball'><parent link='a'/><child link='b'/></joint></robot>", "unknown joint type"),
    ("<robot>", "not valid XML"),
    ("<robot></robot>", "no joints"),
    ("<robot><joint name='j' type='revolute'><parent link='a'/><child link='b'/><origin xyz='0 0'/></joint></robot>",
     "3 finite numbers"),
])
def test_a_bad_urdf_says_what_is_wrong(text, message):
    from warp_cloth.robots import load_urdf

    with pytest.raises(KinematicsError, match=message):
        load_urdf(text)


def _reference_dls(arm, goal, rotation, q, iterations=200, damping=0.05, tolerances=(1e-4, 1e-3)):
    """Damped least squares written out in numpy on the chain's own Jacobian (the kernel's algorithm)."""
    from warp_cloth.robots.chain import rotation_error

    for _ in range(iterations):
        end = arm.tool_pose(q)
        jac = arm.jacobian(q)
        error = goal - end[:3, 3]
        if rotation is not None:
            error = np.concatenate([error, rotation_error(end[:3, :3], rotation)])
        else:
            jac = jac[:3]
        if np.linalg.norm(error[:3]) <= tolerances[0] and np.linalg.norm(error[3:]) <= tolerances[1]:
            return q
        lam = damping * min(1.0, 10.0 * np.linalg.norm(error)) + 1e-6
        step = jac.T @ np.linalg.solve(jac @ jac.T + lam * lam * np.eye(len(error)), error)
        step *= min(1.0, 0.5 / max(np.linalg.norm(step), 1e-300))
        q = np.clip(q + step, arm.lower, arm.upper)
    raise AssertionError("the reference did not converge")


@pytest.mark.parametrize("make", [wc.robots.UR5, wc.robots.RVM1])
def test_the_ik_kernel_follows_a_path_as_numpy_damped_least_squares_does(make):
    arm = make()
    full_pose = arm.dof >= 6
    q0 = np.array([0.0, -1.5, 1.5, -1.57, -1.57, 0.0])[:arm.dof] if full_pose else 0.5 * (arm.lower + arm.upper)
    start = arm.tool_pose(q0)
    step = np.array([0.05, -0.04, 0.1]) if full_pose else np.array([0.0, 0.02, 0.03])  # within the RV-M1's reach
    points = start[:3, 3] + np.linspace(0.0, 1.0, 12)[1:, None] * step
    rotation = start[:3, :3] if full_pose else None
    solved = arm.follow(points, rotation, q0=q0)
    q = q0
    for point, q_kernel in zip(points, solved, strict=True):
        q = _reference_dls(arm, point, rotation, q)
        np.testing.assert_allclose(q_kernel, q, atol=1e-9)
        assert np.linalg.norm(arm.tool_pose(q_kernel)[:3, 3] - point) <= 1e-4


def test_ik_with_a_prismatic_joint_and_a_half_turn_of_the_tool():
    joints = [
        Joint("revolute", (0, 0, 1), rpy_pose((0, 0, 0.5), (0, 0, 0)), np.eye(4), -np.pi, np.pi, 1.0, "yaw"),
        Joint("prismatic", (1, 0, 0), rpy_pose((0.3, 0, 0), (0, 0, 0)), np.eye(4), 0.0, 0.2, 0.5, "slide"),
    ]
    chain = KinematicChain(joints)
    q = chain.ik(np.array([0.0, -0.45, 0.5]), q0=np.array([0.0, 0.0]))  # a quarter turn back, 0.15 m out
    np.testing.assert_allclose(q, [-np.pi / 2, 0.15], atol=1e-3)
    # a UR5 turning its tool half a turn about the vertical: the rotation error's 180-degree branch
    arm = wc.robots.UR5()
    q_true = np.array([0.4, -1.2, 1.4, -1.8, -1.57, 0.3])
    q_start = q_true + np.array([0.0, 0.0, 0.0, 0.0, 0.0, np.pi])
    target = arm.tool_pose(q_true)
    q = arm.ik(target, q0=q_start, restarts=0)
    reached = arm.tool_pose(q)
    assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) <= 1e-4
    assert np.arccos(np.clip((np.trace(reached[:3, :3].T @ target[:3, :3]) - 1) / 2, -1, 1)) <= 1e-3


def test_a_path_ik_failure_names_the_target_and_long_chains_are_refused():
    arm = wc.robots.UR5()
    q0 = np.array([0.0, -1.5, 1.5, -1.57, -1.57, 0.0])
    start = arm.tool_pose(q0)[:3, 3]
    points = start + np.array([[0.0, 0.0, 0.05], [0.0, 0.0, 0.1], [3.0, 0.0, 0.0]])
    with pytest.raises(wc.UnreachableTarget, match="target 2 of 3") as info:
        arm.follow(points, q0=q0)
    assert info.value.position_error > 1.0
    with pytest.raises(KinematicsError, match=r"shape \(S, 3\)"):
        arm.follow(np.zeros((0, 3)))
    joints = [Joint("revolute", (0, 0, 1), np.eye(4), rpy_pose((0.1, 0, 0), (0, 0, 0)), -3, 3, 1, f"j{k}")
              for k in range(13)]
    with pytest.raises(KinematicsError, match="up to 12 joints"):
        KinematicChain(joints).ik(np.array([0.5, 0.0, 0.0]))
