"""USD export: frames and points as the simulator left them, whole-or-nothing writes, file permissions."""

import os

import numpy as np
import pytest
from pxr import Usd, UsdGeom

import warp_cloth as wc


def test_usd_file_has_the_frames_and_last_points_equal_the_simulator(tmp_path, seed_hanging_scene):
    path = tmp_path / "hang.usd"
    sim = wc.Simulator(seed_hanging_scene, dt=1.0e-3, strain_limit=0.1, device="cpu")
    duration, fps = 0.5, 30
    result = sim.run(duration=duration, fps=fps, usd=path)
    assert result.usd == str(path)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == fps
    frames = round(duration * fps)
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == frames
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/cloth"))
    assert mesh
    points = mesh.GetPointsAttr()
    assert points.GetTimeSamples() == [float(k) for k in range(frames + 1)]
    np.testing.assert_array_equal(np.asarray(points.Get(frames)), sim.positions())
    # every frame is its own snapshot: frame 0 is the start, and the cloth moves between frames
    np.testing.assert_array_equal(np.asarray(points.Get(0)), seed_hanging_scene.cloth.positions)
    moves = [np.abs(np.asarray(points.Get(k + 1)) - np.asarray(points.Get(k))).max() for k in range(frames)]
    assert min(moves) > 0.0
    counts = mesh.GetFaceVertexCountsAttr()
    assert counts.GetNumTimeSamples() == 0 and list(counts.Get()) == [4] * (9 * 4)
    extent = np.asarray(mesh.GetExtentAttr().Get(frames))
    np.testing.assert_allclose(extent, [sim.positions().min(0), sim.positions().max(0)])
    assert not [f for f in os.listdir(tmp_path) if f != "hang.usd"]  # no temporary left behind


def test_a_failed_write_leaves_the_old_file_whole(tmp_path, monkeypatch, seed_hanging_scene):
    path = tmp_path / "hang.usd"
    path.write_text("precious")
    from pxr import Sdf

    def refuse(self, *args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(Sdf.Layer, "Export", refuse)
    sim = wc.Simulator(seed_hanging_scene, dt=1.0e-3, device="cpu")
    with pytest.raises(OSError, match="disk full"):
        sim.run(duration=0.1, fps=30, usd=path)
    assert path.read_text() == "precious"
    assert os.listdir(tmp_path) == ["hang.usd"]


def test_written_files_get_the_users_usual_permissions(tmp_path):
    from warp_cloth._atomic import write_text

    umask = os.umask(0o022)
    try:
        write_text(tmp_path / "m.json", "{}")
    finally:
        os.umask(umask)
    assert (tmp_path / "m.json").stat().st_mode & 0o777 == 0o644


# --- what the stage shows: ground, arms, colliders, names, validity ---------------------------------------------

def _run_scene(name, path, **run):
    from warp_cloth.scenefile import load_scene_file

    scene_file = load_scene_file(name)
    if scene_file.task is not None:
        return scene_file, scene_file.task.run(duration=0.1, usd=path, device="cpu", **scene_file.solver, **run)
    sim = wc.Simulator(scene_file.scene, **scene_file.solver, device="cpu")
    return scene_file, sim.run(0.1, fps=30, usd=path, **run)


def _world_box(prim, time=0.0) -> np.ndarray:
    """A prim's world-space bounding box (2, 3) [m] at a time code, as USD computes it from its schema."""
    cache = UsdGeom.BBoxCache(time, [UsdGeom.Tokens.default_])
    box = cache.ComputeWorldBound(prim).ComputeAlignedRange()
    return np.array([box.GetMin(), box.GetMax()])


def test_the_hang_stage_has_the_table_plane_the_towel_and_the_arm_where_the_kinematics_put_it(tmp_path):
    from warp_cloth.colliders import ROBOT_LINK_RADIUS
    from warp_cloth.poses import segment_frame

    path = tmp_path / "hang.usda"
    scene_file, _ = _run_scene("hang", path)
    task = scene_file.task
    stage = Usd.Stage.Open(str(path))
    cloth = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/{task.cloth.name}"))
    assert task.cloth.name == "towel" and cloth  # named after the scene's cloth ([cloth] name)
    ground = UsdGeom.Mesh(stage.GetPrimAtPath("/World/ground"))
    assert ground
    corners = np.asarray(ground.GetPointsAttr().Get())
    np.testing.assert_allclose(corners[:, 2], task.table_height)  # the table top the cloth lies on
    footprint = np.asarray(cloth.GetPointsAttr().Get(0))[:, :2]
    assert np.all(corners[:, :2].min(0) < footprint.min(0) - 0.9) and np.all(corners[:, :2].max(0) > footprint.max(0)
                                                                             + 0.9)
    np.testing.assert_allclose(np.asarray(ground.GetExtentAttr().Get()), [corners.min(0), corners.max(0)], atol=1e-6)
    assert ground.GetDisplayColorAttr().Get() and cloth.GetDisplayColorAttr().Get()
    # the arm: link k joins joint origins k, k + 1 of the UR5's own forward kinematics at each frame's time
    gripper = task.scene.grippers[0]
    dt = scene_file.solver["dt"]
    for code in (0, 1, 3):
        time = round(code / (30 * dt)) * dt  # frame k ends at the substep nearest k / fps
        origins = [f[:3, 3] for f in gripper.arm.frames(gripper.trajectory.q(time))]
        link = UsdGeom.Capsule(stage.GetPrimAtPath("/World/UR5/link1"))
        matrix = np.asarray(link.GetPrim().GetAttribute("xformOp:transform").Get(code)).T
        np.testing.assert_allclose(matrix, segment_frame(origins[1], origins[2]), atol=1e-6)
        assert link.GetHeightAttr().Get() == pytest.approx(np.linalg.norm(origins[2] - origins[1]))
        box = _world_box(link.GetPrim(), code)  # the capsule's extent, moved: both joint origins within it
        assert np.all(box[0] <= np.minimum(origins[1], origins[2]) + 1e-6)
        assert np.all(box[1] >= np.maximum(origins[1], origins[2]) - 1e-6)
        half = [ROBOT_LINK_RADIUS, ROBOT_LINK_RADIUS, 0.5 * np.linalg.norm(origins[2] - origins[1]) + ROBOT_LINK_RADIUS]
        np.testing.assert_allclose(np.asarray(link.GetExtentAttr().Get()), [np.negative(half), half], rtol=1e-6)


def test_the_drape_stage_has_the_table_box_the_ball_and_the_floor_at_their_places(tmp_path):
    path = tmp_path / "drape.usda"
    _run_scene("drape", path)
    stage = Usd.Stage.Open(str(path))
    table = stage.GetPrimAtPath("/World/colliders/table")
    ball = stage.GetPrimAtPath("/World/colliders/ball")
    assert table.IsA(UsdGeom.Cube) and ball.IsA(UsdGeom.Sphere)
    # the scene file: box centre (0, 0, 0.35), half extents (0.4, 0.4, 0.35); ball at (0.62, 0, 0.55), radius 0.12
    np.testing.assert_allclose(_world_box(table), [[-0.4, -0.4, 0.0], [0.4, 0.4, 0.7]], atol=1e-6)
    np.testing.assert_allclose(_world_box(ball), [[0.50, -0.12, 0.43], [0.74, 0.12, 0.67]], atol=1e-6)
    assert not table.GetAttribute("xformOp:transform").GetTimeSamples()  # still: one value, not samples
    floor = UsdGeom.Mesh(stage.GetPrimAtPath("/World/ground"))
    np.testing.assert_allclose(np.asarray(floor.GetPointsAttr().Get())[:, 2], 0.0)


def test_a_moving_collider_is_time_sampled_at_every_frame(tmp_path):
    cloth = wc.Cloth.grid(3, 3, 0.1, plane="xy", origin=(0.0, 0.0, 1.0))
    ball = wc.colliders.Sphere(center=(0, 0, 0), radius=0.05, name="ball",  # along x at 1 m/s, 0.5 m up
                               trajectory=lambda t: np.array([[1, 0, 0, t], [0, 1, 0, 0], [0, 0, 1, 0.5],
                                                              [0, 0, 0, 1]]))
    sim = wc.Simulator(wc.Scene(cloth, colliders=[ball]), dt=1e-3, device="cpu")
    path = tmp_path / "ball.usda"
    sim.run(0.1, fps=30, usd=path)
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath("/World/colliders/ball")
    attribute = prim.GetAttribute("xformOp:transform")
    assert attribute.GetTimeSamples() == [0.0, 1.0, 2.0, 3.0]
    for code in range(4):
        time = round(code / (30 * 1e-3)) * 1e-3  # frame k ends at the substep nearest k / fps
        np.testing.assert_allclose(_world_box(prim, code), [[time - 0.05, -0.05, 0.45], [time + 0.05, 0.05, 0.55]],
                                   atol=1e-6)
    assert not stage.GetPrimAtPath("/World/ground").IsValid()  # no ground in this scene


@pytest.mark.parametrize(("name", "prim"), [("towel", "towel"), ("UR5", "UR5_"), ("ground", "ground_"),
                                            ("colliders", "colliders_")])
def test_the_cloth_prim_is_named_after_the_cloth_and_meets_no_other_prim(tmp_path, name, prim):
    from warp_cloth.tasks import Hang

    cloth = wc.Cloth.grid(4, 3, 0.08, plane="xy", name=name)
    path = tmp_path / "named.usda"
    Hang(cloth, height=0.2).run(duration=0.05, usd=path, device="cpu")
    stage = Usd.Stage.Open(str(path))
    assert stage.GetPrimAtPath(f"/World/{prim}").IsA(UsdGeom.Mesh)
    assert stage.GetPrimAtPath("/World/UR5").IsA(UsdGeom.Xform) and stage.GetPrimAtPath("/World/ground").IsA(
        UsdGeom.Mesh)


def test_every_built_in_scene_writes_a_stage_every_usd_validator_passes(tmp_path):
    from pxr import UsdValidation

    from warp_cloth.scenefile import builtin_scene_files

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert len(validators) >= 30  # usd-core 24+ ships 30 (stage metadata, geometry, shading, physics, ...)
    for name in builtin_scene_files():
        path = tmp_path / f"{name}.usda"
        scene_file, _ = _run_scene(name, path)
        stage = Usd.Stage.Open(str(path))
        errors = UsdValidation.ValidationContext(validators).Validate(stage)
        assert not errors, (name, [e.GetMessage() for e in errors])
        scene = scene_file.task.scene if scene_file.task is not None else scene_file.scene
        assert stage.GetPrimAtPath(f"/World/{scene.cloth.name}").IsA(UsdGeom.Mesh), name
        assert stage.GetPrimAtPath("/World/ground").IsValid() == scene.ground, name
        for collider in scene.colliders:
            assert stage.GetPrimAtPath(f"/World/colliders/{collider.name}").IsValid(), (name, collider.name)
        for prim in stage.Traverse():
            if prim.IsA(UsdGeom.Gprim):  # every shape has its extent and a colour a viewer can show
                assert UsdGeom.Gprim(prim).GetDisplayColorAttr().HasAuthoredValue(), prim.GetPath()
                assert prim.GetAttribute("extent").HasAuthoredValue(), prim.GetPath()
