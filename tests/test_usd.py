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
