"""Hand-written bad inputs across the Python API: each one is refused with a ConfigurationError naming its argument.

Every case is (label, call, name): ``call()`` must raise warp_cloth's ConfigurationError whose message
contains ``name``, the argument as the user wrote it. Nothing is accepted silently (a string for a
boolean, a float or bool for an index, NaN, a negative height) and nothing escapes as a raw Python error.
"""

import math

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth import colliders, garments
from warp_cloth.errors import ConfigurationError
from warp_cloth.robots import UR5, JointTrajectory
from warp_cloth.vision import Camera

NAN, INF = math.nan, math.inf


def grid(**kw):
    return wc.Cloth.grid(**{"nx": 3, "ny": 3, "spacing": 0.1, **kw})


CLOTH = grid()
SCENE_CLOTH = grid(nx=4, ny=4)
TOWEL = garments.towel(0.2, 0.1, 0.05)
ARM = UR5()
TRAJECTORY = JointTrajectory([0.0, 1.0], [np.zeros(6), np.zeros(6)])
MATERIAL = dict(density=0.2, k_structural=1.0, k_shear=1.0, k_bending=1.0, d_structural=0.0, d_shear=0.0,
                d_bending=0.0)


def scene(**kw):
    return wc.Scene(SCENE_CLOTH, **kw)


def gripper(**kw):
    return wc.grippers.Gripper(ARM, TRAJECTORY, **kw)


def camera(**kw):
    return Camera(**{"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0, **kw})


def cases():
    out = []

    def add(label, call, name):
        out.append(pytest.param(call, name, id=label))

    # Cloth.grid
    for value in (1, 0, -3, 2.0, 3.5, True, "3", None, np.float64(3.0)):
        add(f"grid-nx-{value!r}", lambda v=value: grid(nx=v), "nx")
        add(f"grid-ny-{value!r}", lambda v=value: grid(ny=v), "ny")
    for value in (0.0, -0.1, NAN, INF, "0.1", True, None, [0.1, 0.1, 0.1], [], [0.1, -0.1], ["a", "b"]):
        add(f"grid-spacing-{value!r}", lambda v=value: grid(spacing=v), "spacing")
    for value in ("xx", "XY", "", 0, None, True):
        add(f"grid-plane-{value!r}", lambda v=value: grid(plane=v), "plane")
    for value in ((0, 0), (0, 0, 0, 0), (NAN, 0, 0), (INF, 0, 0), ("0", "0", "0"), (True, False, True), "abc", None):
        add(f"grid-origin-{value!r}", lambda v=value: grid(origin=v), "origin")
    for value in (0.0, -1.0, NAN, INF, "0.1", True):
        add(f"grid-particle_mass-{value!r}", lambda v=value: grid(particle_mass=v), "particle_mass")
    for value in ("a b", "", "1cloth", 3, None):
        add(f"grid-name-{value!r}", lambda v=value: grid(name=v), "name")
    for value in ("cotton", None, 1.0, {"density": 1}):
        add(f"grid-material-{value!r}", lambda v=value: grid(material=v), "material")
    add("grid-too-big", lambda: grid(nx=200000, ny=200000), "Cloth.grid(nx=200000, ny=200000)")

    # Cloth
    good = [[0, 0, 0], [1, 0, 0]]
    add("cloth-positions-nan", lambda: wc.Cloth([[0, 0, 0], [NAN, 0, 0]], springs={}), "positions")
    add("cloth-positions-str", lambda: wc.Cloth([["a", 0, 0], [1, 0, 0]], springs={}), "positions")
    add("cloth-positions-bool", lambda: wc.Cloth([[True, 0, 0], [1, 0, 0]], springs={}), "positions")
    add("cloth-positions-2d", lambda: wc.Cloth([[0, 0], [1, 0]], springs={}), "positions")
    add("cloth-positions-one", lambda: wc.Cloth([[0, 0, 0]], springs={}), "positions")
    add("cloth-springs-list", lambda: wc.Cloth(good, springs=[[0, 1]]), "springs")
    add("cloth-springs-type", lambda: wc.Cloth(good, springs={"elastic": [[0, 1]]}), "springs")
    add("cloth-springs-float", lambda: wc.Cloth(good, springs={"structural": [[0.0, 1.0]]}), "springs")
    add("cloth-springs-range", lambda: wc.Cloth(good, springs={"structural": [[0, 2]]}), "springs")
    add("cloth-springs-self", lambda: wc.Cloth(good, springs={"structural": [[1, 1]]}), "springs")
    add("cloth-masses-zero", lambda: wc.Cloth(good, springs={}, masses=[1.0, 0.0]), "masses")
    add("cloth-masses-length", lambda: wc.Cloth(good, springs={}, masses=[1.0]), "masses")
    add("cloth-masses-nan", lambda: wc.Cloth(good, springs={}, masses=[1.0, NAN]), "masses")
    add("cloth-areas-negative", lambda: wc.Cloth(good, springs={}, areas=[1.0, -1.0]), "areas")
    add("cloth-faces-float", lambda: wc.Cloth(good, springs={}, faces=[[0.0, 1.0, 1.0]]), "faces")
    add("cloth-faces-range", lambda: wc.Cloth(good, springs={}, faces=[[0, 1, 5]]), "faces")
    add("cloth-name", lambda: wc.Cloth(good, springs={}, masses=[1, 1], name="my cloth"), "name")
    add("cloth-points-float", lambda: wc.Cloth(good, springs={}, masses=[1, 1], points={"a": 1.0}), "points")
    add("cloth-points-bool", lambda: wc.Cloth(good, springs={}, masses=[1, 1], points={"a": True}), "points")
    add("cloth-points-range", lambda: wc.Cloth(good, springs={}, masses=[1, 1], points={"a": 2}), "points")

    # Material
    for field in ("density", "k_structural", "k_shear", "k_bending", "d_structural", "air_damping", "thickness"):
        for value in (-1.0, NAN, "1", True):
            add(f"material-{field}-{value!r}", lambda f=field, v=value: wc.Material(**{**MATERIAL, f: v}),
                f"Material.{field}")
    add("material-density-zero", lambda: wc.Material(**{**MATERIAL, "density": 0.0}), "Material.density")

    # Scene and pins
    for value in ("no", "yes", 1, 0, None, "false"):
        add(f"scene-ground-{value!r}", lambda v=value: scene(ground=v), "ground")
    for value in (NAN, INF, "0", True, None, [0.0]):
        add(f"scene-ground_height-{value!r}", lambda v=value: scene(ground_height=v), "ground_height")
    for value in (-0.1, NAN, "0.5", True):
        add(f"scene-ground_friction-{value!r}", lambda v=value: scene(ground_friction=v), "ground_friction")
    for value in ((0, 0), (0, 0, NAN), "down", ("0", "0", "-9.8"), None):
        add(f"scene-gravity-{value!r}", lambda v=value: scene(gravity=v), "gravity")
    for value in ((1, 0), (INF, 0, 0), "east"):
        add(f"scene-wind-{value!r}", lambda v=value: scene(wind=v), "wind")
    add("scene-table", lambda: scene(table="box"), "table")
    add("scene-colliders-str", lambda: scene(colliders="sphere"), "colliders")
    add("scene-colliders-item", lambda: scene(colliders=[1]), "colliders")
    add("scene-cloth", lambda: wc.Scene("cloth"), "cloth")
    add("scene-add_collider", lambda: scene().add_collider("box"), "add_collider")
    add("scene-add_gripper", lambda: scene().add_gripper(None), "add_gripper")
    for value in ([1.7], [True], [False], 1.0, True, [16], [-1], ["no_such_point"], [], [[0.5]], None, [None]):
        add(f"pin-{value!r}", lambda v=value: scene().pin(v), "pin indices")
    for value in ([2.0], [True], [99], []):
        add(f"unpin-{value!r}", lambda v=value: scene().unpin(v), "unpin indices")

    # garments
    for fn, label in ((garments.towel, "towel"), (garments.shirt, "shirt"), (garments.pants, "pants")):
        for value in (0.0, -0.02, NAN, "0.02", True):
            add(f"{label}-spacing-{value!r}", lambda f=fn, v=value: f(spacing=v), "spacing")
        for value in ("ab", 0, None):
            add(f"{label}-plane-{value!r}", lambda f=fn, v=value: f(spacing=0.05, plane=v), "plane")
        add(f"{label}-name", lambda f=fn: f(spacing=0.05, name="a-b"), "name")
        add(f"{label}-material", lambda f=fn: f(spacing=0.05, material="cotton"), "material")
        add(f"{label}-origin", lambda f=fn: f(spacing=0.05, origin=(0, 0)), "origin")
    for value in (0.0, -1.0, "0.6", True, NAN):
        add(f"towel-width-{value!r}", lambda v=value: garments.towel(width=v), "width")
        add(f"towel-height-{value!r}", lambda v=value: garments.towel(height=v), "height")
    add("towel-spacing-larger", lambda: garments.towel(0.2, 0.1, 0.5), "spacing")
    for fn, label in ((garments.shirt, "shirt"), (garments.pants, "pants")):
        for value in (0, 3, 1.0, True, "2"):
            add(f"{label}-layers-{value!r}", lambda f=fn, v=value: f(spacing=0.05, layers=v), "layers")
        add(f"{label}-layer_gap", lambda f=fn: f(spacing=0.05, layer_gap=-0.01), "layer_gap")
        add(f"{label}-too-fine", lambda f=fn: f(spacing=1e-6), "garment at spacing")
    for field in ("body_width", "body_length", "armhole", "sleeve_length", "neck_width"):
        add(f"shirt-{field}", lambda f=field: garments.shirt(spacing=0.05, **{f: -0.1}), field)
    for field in ("waist_width", "length", "rise", "leg_width"):
        add(f"pants-{field}", lambda f=field: garments.pants(spacing=0.05, **{f: "1"}), field)

    # meshes
    import trimesh

    box = trimesh.creation.box()
    add("mesh-quads", lambda: wc.meshes.cloth_from_mesh(box, quads="yes"), "quads")
    add("mesh-name", lambda: wc.meshes.cloth_from_mesh(box, name="a b"), "name")
    add("mesh-material", lambda: wc.meshes.cloth_from_mesh(box, material=None), "material")
    add("mesh-missing", lambda: wc.meshes.cloth_from_mesh("/no/such/file.obj"), "mesh file")

    # colliders
    for value in (0.0, -0.1, NAN, "0.1", True, None):
        add(f"sphere-radius-{value!r}", lambda v=value: colliders.Sphere((0, 0, 0), v), "radius")
        add(f"capsule-radius-{value!r}", lambda v=value: colliders.Capsule((0, 0, 0), (1, 0, 0), v), "radius")
    for value in ((0, 0), (NAN, 0, 0), "here", (True, 0, 0)):
        add(f"sphere-center-{value!r}", lambda v=value: colliders.Sphere(v, 0.1), "center")
        add(f"box-center-{value!r}", lambda v=value: colliders.Box(v, (1, 1, 1)), "center")
        add(f"capsule-p0-{value!r}", lambda v=value: colliders.Capsule(v, (1, 0, 0), 0.1), "p0")
    for value in ((1, 1), (1, 1, 0), (1, -1, 1), (1, 1, NAN), "big"):
        add(f"box-half_extents-{value!r}", lambda v=value: colliders.Box((0, 0, 0), v), "half_extents")
    for value in (-0.1, NAN, "0.5", True):
        add(f"sphere-friction-{value!r}", lambda v=value: colliders.Sphere((0, 0, 0), 0.1, friction=v), "friction")
    add("sphere-static_friction", lambda: colliders.Sphere((0, 0, 0), 0.1, friction=0.5, static_friction=0.2),
        "static_friction")
    add("sphere-pose", lambda: colliders.Sphere((0, 0, 0), 0.1, pose=np.ones((3, 3))), "pose")
    add("sphere-trajectory", lambda: colliders.Sphere((0, 0, 0), 0.1, trajectory="up"), "trajectory")
    add("sphere-name", lambda: colliders.Sphere((0, 0, 0), 0.1, name=3), "name")
    add("box-rotation", lambda: colliders.Box((0, 0, 0), (1, 1, 1), rotation=np.ones((3, 3))), "rotation")

    # grippers
    for value in (-1.0, NAN, "0", True):
        add(f"gripper-close_at-{value!r}", lambda v=value: gripper(close_at=v), "close_at")
    for value in (0.0, NAN, "1", True):
        add(f"gripper-open_at-{value!r}", lambda v=value: gripper(open_at=v), "open_at")
    add("gripper-open-before-close", lambda: gripper(close_at=1.0, open_at=0.5), "open_at")
    for value in (0.0, -0.02, INF, "0.02", True):
        add(f"gripper-radius-{value!r}", lambda v=value: gripper(radius=v), "radius")
    for value in (0, -1, 1.5, True, "2"):
        add(f"gripper-nearest-{value!r}", lambda v=value: gripper(nearest=v), "nearest")
    for value in ([1.5], [True], [-1], [], [None]):
        add(f"gripper-particles-{value!r}", lambda v=value: gripper(particles=v), "particles")
    add("gripper-both", lambda: gripper(particles=[0], nearest=2), "nearest")
    add("gripper-name", lambda: gripper(name=None), "name")
    add("gripper-arm", lambda: wc.grippers.Gripper("ur5", TRAJECTORY), "arm")
    add("gripper-trajectory", lambda: wc.grippers.Gripper(ARM, [0, 1]), "trajectory")

    # camera
    for field, values in (("fx", (0.0, -1.0, "500", True)), ("cx", (NAN, "320", True, None)),
                          ("k1", (INF, "0")), ("width", (0, 640.0, True, "640")), ("height", (-1, 1.5))):
        for value in values:
            add(f"camera-{field}-{value!r}", lambda f=field, v=value: camera(**{f: v}), field)
    add("camera-pose-shape", lambda: camera(pose=np.eye(3)), "pose")
    add("camera-pose-str", lambda: camera(pose="identity"), "pose")
    for value in (0.0, 180.0, -10.0, NAN, "60"):
        add(f"camera-fov_deg-{value!r}", lambda v=value: Camera.looking_at((0, 0, 1), (0, 0, 0), up=(0, 1, 0),
                                                                            fov_deg=v), "fov_deg")
    add("camera-eye", lambda: Camera.looking_at((0, 0), (0, 0, 0)), "eye")
    add("camera-target", lambda: Camera.looking_at((0, 0, 1), (0, NAN, 0)), "target")
    add("camera-looking-width", lambda: Camera.looking_at((0, 0, 1), (0, 0, 0), up=(0, 1, 0), width=1.5), "width")

    # tasks
    for value in (0.0, -0.3, NAN, INF, "0.6", True, None):
        add(f"hang-height-{value!r}", lambda v=value: wc.tasks.Hang(TOWEL, height=v), "height")
    for value in (0.0, -0.5, NAN, "0.5", True):
        add(f"hang-speed-{value!r}", lambda v=value: wc.tasks.Hang(TOWEL, speed=v), "speed")
        add(f"spread-speed-{value!r}", lambda v=value: wc.tasks.Spread(TOWEL, speed=v), "speed")
        add(f"fold-speed-{value!r}", lambda v=value: wc.tasks.Fold(TOWEL, speed=v), "speed")
    for value in ("nowhere", 1.5, True, 10**6, -1, None, ["bottom_left", "top_left"]):
        add(f"hang-grasp-{value!r}", lambda v=value: wc.tasks.Hang(TOWEL, grasp=v), "grasp")
    for value in (("bottom_left",), ("bottom_left", "a", "b"), "bottom_left", ("bottom_left", 2.5),
                  ("bottom_left", "bottom_left"), ("bottom_left", "nowhere")):
        add(f"spread-grasps-{value!r}", lambda v=value: wc.tasks.Spread(TOWEL, grasps=v), "grasps")
        add(f"fold-grasps-{value!r}", lambda v=value: wc.tasks.Fold(TOWEL, grasps=v), "grasps")
    for value in (-0.1, NAN, "1", 0.01):
        add(f"spread-span-{value!r}", lambda v=value: wc.tasks.Spread(TOWEL, span=v), "span")
    add("spread-span-too-long", lambda: wc.tasks.Spread(TOWEL, span=0.5), "span")
    add("run_batch-empty", lambda: wc.tasks.run_batch([]), "tasks")
    add("run_batch-task", lambda: wc.tasks.run_batch(wc.tasks.Hang(TOWEL)), "tasks")
    add("cloth-masses-str", lambda: wc.Cloth(good, springs={}, masses=["1", "1"]), "masses")
    add("cloth-areas-bool", lambda: wc.Cloth(good, springs={}, areas=[True, True]), "areas")
    add("fold-targets-short", lambda: wc.tasks.Fold(TOWEL, targets=("top_left",)), "targets")
    add("fold-targets-self", lambda: wc.tasks.Fold(TOWEL, targets=("bottom_left", "top_right")), "targets[0]")
    for value in (-0.1, NAN, "0.7", True):
        add(f"task-table_height-{value!r}", lambda v=value: wc.tasks.Hang(TOWEL, table_height=v), "table_height")
    add("task-table_height-box-zero", lambda: wc.tasks.Hang(TOWEL, table_height=0.0, table="box"), "table_height")
    for value in (-0.5, NAN, "0.5"):
        add(f"task-hold-{value!r}", lambda v=value: wc.tasks.Hang(TOWEL, hold=v), "hold")
    for value in (INF, "0", True):
        add(f"task-arm_height-{value!r}", lambda v=value: wc.tasks.Hang(TOWEL, arm_height=v), "arm_height")
    for value in ("yes", 1, None):
        add(f"task-arm_colliders-{value!r}", lambda v=value: wc.tasks.Hang(TOWEL, arm_colliders=v), "arm_colliders")
    for value in ("round", "", None, 3):
        add(f"task-table-{value!r}", lambda v=value: wc.tasks.Hang(TOWEL, table=v), "table")
    n = TOWEL.particle_count
    add("task-start_positions-shape", lambda: wc.tasks.Hang(TOWEL, start_positions=np.zeros((n - 1, 3))),
        "start_positions")
    add("task-start_positions-nan", lambda: wc.tasks.Hang(TOWEL, start_positions=np.full((n, 3), NAN)),
        "start_positions")
    add("task-bases-str", lambda: wc.tasks.Hang(TOWEL, bases="left"), "bases")
    add("task-bases-empty", lambda: wc.tasks.Hang(TOWEL, bases=[]), "bases")
    add("task-cloth", lambda: wc.tasks.Hang("towel"), "cloth")
    return out


CASES = cases()


def test_at_least_150_cases():
    assert len(CASES) >= 150


@pytest.mark.parametrize(("call", "name"), CASES)
def test_refused_naming_the_argument(call, name):
    with pytest.raises(ConfigurationError) as caught:
        call()
    assert name in str(caught.value), f"message {str(caught.value)!r} does not name {name!r}"


@pytest.mark.parametrize(("task", "name"), [
    (lambda: wc.tasks.Hang(TOWEL, height=5.0), "height=5 m"),
    (lambda: wc.tasks.Spread(TOWEL, start_positions=TOWEL.positions * [0.6, 1.0, 1.0],
                             bases=[[3.0, 3.0, 0.0, 0.0]] * 2), "grasps[0]='bottom_left'"),
    (lambda: wc.tasks.Fold(TOWEL, arm_height=-0.6), "the fold onto targets[0]"),
    (lambda: wc.tasks.Hang(TOWEL, bases=[[3.0, 3.0, 0.0, 0.0]]), "grasp='bottom_right'"),
])
def test_out_of_reach_names_the_task_argument(task, name):
    """A path beyond the arm's reach is IK's UnreachableTarget, and its message names the task argument."""
    from warp_cloth.robots import UnreachableTarget

    with pytest.raises(UnreachableTarget) as caught:
        task()
    assert name in str(caught.value)


def test_valid_inputs_still_build():
    """The checks refuse only bad values: numpy scalars, integer spacings and point names are still fine."""
    cloth = wc.Cloth.grid(np.int64(3), 3, np.float32(0.1), origin=np.zeros(3), particle_mass=np.float64(0.01))
    scene = wc.Scene(cloth, ground=np.bool_(True), ground_height=np.float32(0.0))
    scene.pin(np.array([0, 1])).pin(["top_left"]).unpin(1)
    assert scene.pinned.tolist() == [0, 6]
    assert scene.ground is True
    hang = wc.tasks.Hang(TOWEL, height=0.3, speed=1)
    assert hang.gripper.particles == [TOWEL.points["bottom_right"]]


def robot_cases():
    from warp_cloth.robots import Arc, Line

    out = []

    def add(label, call, name):
        out.append(pytest.param(call, name, id=label))

    for value in (0.0, -0.1, NAN, "0.5", True, None):
        add(f"line-speed-{value!r}", lambda v=value: Line((0, 0, 1), v), "Line speed")
        add(f"arc-speed-{value!r}", lambda v=value: Arc((0, 0, 0), (1, 0, 0), v), "Arc speed")
    for value in ((0, 0), (NAN, 0, 0), ("0", "0", "1"), (True, 0, 0), "up"):
        add(f"line-end-{value!r}", lambda v=value: Line(v, 0.5), "Line end")
        add(f"arc-center-{value!r}", lambda v=value: Arc(v, (1, 0, 0), 0.5), "Arc center")
    for value in (0.0, 7.0, NAN, "pi"):
        add(f"arc-turn-{value!r}", lambda v=value: Arc((0, 0, 0), (1, 0, 0), 0.5, turn=v), "Arc turn")
    add("arc-normal", lambda: Arc((0, 0, 0), (1, 0, 0), 0.5, normal=(0, 1)), "Arc normal")
    add("trajectory-times-str", lambda: JointTrajectory(["0", "1"], np.zeros((2, 6))), "times")
    add("trajectory-values-1d", lambda: JointTrajectory([0, 1], [0.0, 1.0]), "joint_values")
    add("trajectory-values-nan", lambda: JointTrajectory([0, 1], np.full((2, 6), NAN)), "joint_values")
    add("trajectory-sample_length", lambda: JointTrajectory.from_path(ARM, np.zeros(6), [Line((0, 0, 1), 0.5)],
                                                                      sample_length=0.0), "sample_length")
    add("trajectory-q_start", lambda: JointTrajectory.from_path(ARM, np.zeros(5), [Line((0, 0, 1), 0.5)]), "q_start")
    for field, value in (("restarts", -1), ("restarts", 1.5), ("iterations", 0), ("iterations", True),
                         ("position_tolerance", 0.0), ("rotation_tolerance", NAN), ("damping", -1.0),
                         ("seed", "0")):
        add(f"ik-{field}-{value!r}", lambda f=field, v=value: ARM.ik((0.3, 0.1, 0.3), **{f: v}), field)
    add("ik-target-str", lambda: ARM.ik("home"), "target")
    add("ik-target-shape", lambda: ARM.ik((0.3, 0.1)), "target")
    add("chain-base", lambda: UR5(base=np.eye(3)), "base")
    add("chain-tool-str", lambda: UR5(tool="long"), "tool")
    return out


@pytest.mark.parametrize(("call", "name"), robot_cases())
def test_robot_arguments_refused_naming_them(call, name):
    """robots/ cannot import warp_cloth's errors (it sits below); it raises its own KinematicsError, by name."""
    from warp_cloth.robots import KinematicsError

    with pytest.raises(KinematicsError) as caught:
        call()
    assert name in str(caught.value), f"message {str(caught.value)!r} does not name {name!r}"
