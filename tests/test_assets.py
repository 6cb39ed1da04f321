"""The shipped example meshes and ``wc.default_device()``: what the README's examples rely on."""

import filecmp

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth.assets import _make


def test_the_assets_are_listed_and_found_and_an_unknown_name_is_refused():
    assert wc.assets.names() == ["bowl.obj", "tshirt.obj"]
    assert all(wc.assets.path(n).is_file() for n in wc.assets.names())
    with pytest.raises(wc.ConfigurationError, match="name must be one of the shipped assets"):
        wc.assets.path("my_garment.obj")


def test_the_bowl_is_closed_with_its_inside_in_the_walls():
    bowl = wc.colliders.Mesh(str(wc.assets.path("bowl.obj")))
    # Inside the 1 cm floor (z 0..0.01), in the cavity above it, above the bowl, inside the wall at r = 0.115.
    points = np.array([[0, 0, 0.005], [0, 0, 0.05], [0, 0, 0.2], [0.115, 0, 0.06]])
    distance = bowl.signed_distance(points, 0.0)
    np.testing.assert_allclose(distance[:3], [-0.005, 0.04, np.hypot(0.11, 0.13)], atol=2e-3)  # last: the inner rim
    assert distance[3] < 0


def test_the_tshirt_imports_as_the_pattern_it_was_made_from():
    shirt = wc.Cloth.from_mesh(wc.assets.path("tshirt.obj"), material=wc.materials.SILK)
    pattern = _make.tshirt()
    assert shirt.particle_count == pattern.particle_count == 189
    np.testing.assert_allclose(np.sort(shirt.positions, axis=0), np.sort(pattern.positions, axis=0), atol=1e-6)
    assert len(shirt.springs["structural"]) == len(pattern.springs["structural"])
    assert shirt.positions[:, 2].min() == pytest.approx(0.0, abs=1e-9)


def test_the_shipped_files_are_what_the_maker_writes(tmp_path):
    _make.main(tmp_path)
    for name in wc.assets.names():
        assert filecmp.cmp(tmp_path / name, wc.assets.path(name), shallow=False), name


@pytest.mark.parametrize(("count", "expected"), [(0, "cpu"), (1, "cuda:0"), (2, "cuda:0")])
def test_default_device_is_cuda_when_present_else_the_cpu(monkeypatch, count, expected):
    monkeypatch.setattr(wp, "get_cuda_device_count", lambda: count)
    assert wc.default_device() == expected


def test_default_device_runs_a_simulator_here():
    device = wc.default_device()
    assert device == ("cuda:0" if wp.get_cuda_device_count() else "cpu")
    scene = wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1))
    assert str(wc.Simulator(scene, dt=1e-3, device=device).device) == device
