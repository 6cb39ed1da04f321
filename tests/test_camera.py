"""Camera: calibration, rendering, dissimilarity, material fitting and the database of states."""

import dataclasses

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth import cli, dataset
from warp_cloth import vision as cm
from warp_cloth.experiments import two_corner_scene
from warp_cloth.vision.fitting import _scaled


def test_calibration_recovers_a_camera_from_its_exact_projections():
    world, image, truth = cm.paper_calibration_layout()
    found, rms = cm.calibrate(world, image, width=truth.width, height=truth.height)
    assert rms < 1e-6
    np.testing.assert_allclose([found.fx, found.fy, found.cx, found.cy], [truth.fx, truth.fy, truth.cx, truth.cy],
                               rtol=1e-8)
    np.testing.assert_allclose(found.pose, truth.pose, atol=1e-8)
    assert found.k1 == pytest.approx(truth.k1, abs=1e-8)


def test_calibration_with_half_a_pixel_of_noise():
    world, image, truth = cm.paper_calibration_layout(noise_px=0.5, seed=3)
    found, rms = cm.calibrate(world, image, width=truth.width, height=truth.height)
    assert rms < 1.0
    assert found.fx == pytest.approx(truth.fx, rel=0.01) and found.fy == pytest.approx(truth.fy, rel=0.01)


@pytest.mark.parametrize(("change", "message"), [
    (lambda w, i: (w[:5], i[:5]), "at least 6"),
    (lambda w, i: (w[:50], i[:50]), "coplanar"),
    (lambda w, i: (np.where(np.arange(len(w))[:, None] == 3, np.nan, w), i), "NaN"),
    (lambda w, i: (w, i[:, :1]), r"\(n, 2\)"),
])
def test_degenerate_calibration_input_is_refused_clearly(change, message):
    world, image, _ = cm.paper_calibration_layout()
    with pytest.raises(wc.ConfigurationError, match=message):
        cm.calibrate(*change(world, image))


def test_project_and_back_project_are_inverse_with_distortion():
    camera = cm.Camera.looking_at(eye=(0.5, -1.0, 1.2), target=(0.3, 0.2, 0.8), width=320, height=240, k1=-0.1, k2=0.02)
    points = np.random.default_rng(0).uniform([0, 0, 0.6], [0.6, 0.4, 1.0], size=(50, 3))
    pixels = camera.project(points)
    depth = camera.to_camera(points)[:, 2]
    np.testing.assert_allclose(camera.back_project(pixels, depth), points, atol=1e-6)


def flat_towel_view(distance=1.0):
    towel = wc.garments.towel(0.4, 0.3, 0.02, plane="xy")
    camera = cm.Camera.looking_at(eye=(0.2, 0.15, distance), target=(0.2, 0.15, 0.0), up=(0, 1, 0), width=320,
                                  height=240, fov_deg=50)
    return towel, camera


def test_a_flat_towel_seen_straight_on_fills_its_projected_rectangle_at_its_distance():
    towel, camera = flat_towel_view(1.0)
    depth = cm.render_depth((towel.positions, towel.faces), camera)
    silhouette = depth > 0
    corners = camera.project([[0, 0, 0], [0.4, 0, 0], [0.4, 0.3, 0], [0, 0.3, 0]])
    rows, columns = np.mgrid[0:camera.height, 0:camera.width]
    u, v = columns + 0.5, rows + 0.5
    rectangle = (u >= corners[:, 0].min()) & (u <= corners[:, 0].max()) & (v >= corners[:, 1].min()) \
        & (v <= corners[:, 1].max())
    assert 1.0 - cm.dissimilarity(silhouette, rectangle) / 100.0 > 0.98
    assert np.abs(depth[silhouette] - 1.0).max() < 1e-3
    points = cm.point_cloud(depth, camera)
    assert np.abs(points[:, 2]).max() < 1e-3  # back-projected onto the towel's plane


def test_dissimilarity_is_0_for_a_frame_with_itself_and_100_for_disjoint_ones(tmp_path):
    towel, camera = flat_towel_view()
    frame = (towel.positions, towel.faces)
    silhouette = cm.render_silhouette(frame, camera)
    assert cm.dissimilarity(silhouette, silhouette) == 0.0
    assert cm.dissimilarity(silhouette, ~silhouette) == 100.0
    cm.write_png(tmp_path / "mask.png", silhouette)
    assert cm.compare(frame, tmp_path / "mask.png", camera=camera)["dissimilarity_percent"] == 0.0
    depth = cm.render_depth(frame, camera)
    cm.write_png(tmp_path / "depth.png", depth)
    read = cm.read_png(tmp_path / "depth.png")
    assert np.abs(read - depth).max() <= 0.0005 + 1e-7  # millimetre PNG
    result = wc.vision.compare(frame, read, camera=camera)
    assert result["dissimilarity_percent"] == 0.0 and result["depth_rmse_m"] < 1e-3
    assert cm.compare(frame, towel.positions)["chamfer_m"] == pytest.approx(0.0, abs=1e-7)
    shifted = towel.positions + [0.0, 0.0, 0.01]
    assert cm.chamfer(shifted, towel.positions) == pytest.approx(0.01, rel=1e-4)
    assert cm.chamfer(towel.positions[:10], towel.positions, one_sided=True) == 0.0


BASE = wc.Material(density=0.2, k_structural=3.0, k_shear=0.3, k_bending=0.03, d_structural=0.02, d_shear=0.002,
                   d_bending=0.0002, air_damping=0.5, thickness=0.002)


def test_material_fitting_recovers_the_stiffness_of_a_synthetic_observation():
    truth = _scaled(BASE, "stiffness", 1.7)
    sim = wc.Simulator(two_corner_scene(truth), dt=1e-3, device="cpu", strain_limit=None)
    sim.run(3.0)
    camera = cm.Camera.looking_at(eye=(0.125, -1.0, 0.85), target=(0.125, 0, 0.85), width=160, height=120,
                                  fov_deg=30)
    for observed in (sim.positions(), cm.render_silhouette(sim, camera)):
        fit = cm.fit_material(two_corner_scene, BASE, observed, camera=camera, duration=3.0, device="cpu",
                              strain_limit=None)
        assert fit.scale == pytest.approx(1.7, rel=0.1)
        assert fit.material.k_structural == pytest.approx(3.0 * fit.scale)


def test_the_database_recovers_the_grasp_of_held_out_observations(tmp_path):
    towel = wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)
    grasps = [0, 3, 6, 14, 20, 28, 31, 34]
    entries = dataset.generate(towel, tmp_path / "db", grasps=grasps, materials={"seed": wc.materials.SEED_TABLE_I},
                               height=0.5, dt=1e-3, device="cpu")
    assert len(entries) == len(grasps) and (tmp_path / "db" / "index.json").is_file()
    camera = dataset.load_camera(tmp_path / "db")
    # Held out: a 20 % stiffer cloth, seen with Kinect-like depth noise.
    stiffer = dataclasses.replace(wc.materials.SEED_TABLE_I, k_structural=1.2 * wc.materials.SEED_TABLE_I.k_structural)
    held = dataset.generate(towel, tmp_path / "held", grasps=grasps, materials={"stiffer": stiffer}, camera=camera,
                            height=0.5, dt=1e-3, device="cpu")
    rng = np.random.default_rng(1)
    right = 0
    for entry in held:
        with np.load(tmp_path / "held" / entry["file"]) as data:
            depth = data["depth"]
        noisy = np.where(depth > 0, depth + rng.normal(size=depth.shape) * cm.KINECT_NOISE * depth**2, 0.0)
        right += dataset.lookup(tmp_path / "db", depth=noisy)[0]["grasp"] == entry["grasp"]
    assert right >= 0.9 * len(held)
    # A rerun finds every state on disk and simulates nothing.
    again = dataset.generate(towel, tmp_path / "db", grasps=grasps, materials={"seed": wc.materials.SEED_TABLE_I},
                             height=0.5, dt=1e-3, device="cpu")
    assert [e["file"] for e in again] == [e["file"] for e in entries]


def test_cli_dataset_and_lookup(tmp_path, capsys):
    out = tmp_path / "db"
    assert cli.main(["dataset", "towel", "--grasp", "all-corners", "--out", str(out), "--device", "cpu",
                     "--no-progress", "--dt", "1e-3", "--height", "0.3"]) == 0
    assert "4 states of towel" in capsys.readouterr().out
    entry = next(e for e in dataset._read_index(out) if e["grasp"] == "bottom_right")
    with np.load(out / entry["file"]) as data:
        cm.write_png(tmp_path / "query.png", data["silhouette"])
    assert cli.main(["lookup", str(out), str(tmp_path / "query.png"), "-k", "1"]) == 0
    assert "grasp bottom_right" in capsys.readouterr().out


@pytest.mark.cuda
def test_cuda_renders_and_fits_like_the_cpu():
    import warp as wp

    assert wp.is_cuda_available(), "no CUDA device: run the cuda tests on a GPU machine"
    towel, camera = flat_towel_view()
    frame = (towel.positions + np.random.default_rng(0).normal(scale=0.01, size=towel.positions.shape), towel.faces)
    cpu = cm.render_depth(frame, camera, device="cpu")
    gpu = cm.render_depth(frame, camera, device="cuda:0")
    assert cm.dissimilarity(cpu > 0, gpu > 0) < 0.5  # edge pixels may round either way
    both = (cpu > 0) & (gpu > 0)
    assert np.abs(cpu[both] - gpu[both]).max() < 1e-4
    truth = _scaled(BASE, "stiffness", 1.7)
    sim = wc.Simulator(two_corner_scene(truth), dt=1e-3, device="cuda:0", strain_limit=None)
    sim.run(3.0)
    fit = cm.fit_material(two_corner_scene, BASE, sim.positions(), duration=3.0, device="cuda:0",
                          strain_limit=None)
    assert fit.scale == pytest.approx(1.7, rel=0.1)
