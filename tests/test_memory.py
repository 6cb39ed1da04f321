"""The memory estimate checked before allocation (warp_cloth._memory)."""

import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth import _memory
from warp_cloth.errors import ConfigurationError


def test_estimates_grow_with_size_and_worlds():
    assert _memory.host_bytes(100) == 100 * (_memory.HOST_BYTES_PER_PARTICLE + 6 * _memory.HOST_BYTES_PER_SPRING)
    assert _memory.device_bytes(100, 600, worlds=4) == 4 * _memory.device_bytes(100, 600)


def test_estimate_is_conservative_for_a_real_grid():
    """The host estimate is at least what the grid's own arrays hold."""
    cloth = wc.Cloth.grid(nx=50, ny=40, spacing=0.01)
    held = cloth.positions.nbytes + cloth._rest_positions.nbytes + cloth.masses.nbytes + cloth.areas.nbytes \
        + cloth.faces.nbytes + sum(s.nbytes for s in cloth.springs.values())
    assert _memory.host_bytes(cloth.particle_count, cloth.spring_count) > 2 * held


def test_huge_grid_is_refused_before_allocating():
    with pytest.raises(ConfigurationError, match=r"Cloth.grid\(nx=20000, ny=20000\) needs about .* GiB of host "
                                                 r"memory and .* GiB is available"):
        wc.Cloth.grid(nx=20000, ny=20000, spacing=0.001)


def test_refusal_compares_with_the_available_memory():
    _memory.check_cloth_fits("small", 10, available=10**9)
    with pytest.raises(ConfigurationError, match="small needs about"):
        _memory.check_cloth_fits("small", 10, available=100)
    _memory.check_cloth_fits("unknown", 10**12, available=None)  # memory cannot be read: nothing refused


def test_model_refused_when_the_device_cannot_hold_it():
    scene = wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1))
    cpu = wp.get_device("cpu")
    with pytest.raises(ConfigurationError, match=r"a Model of 1000 world\(s\) x 9 particles .* host memory"):
        _memory.check_model_fits(9, scene.cloth.spring_count, 1000, cpu, available=10**5)
    _memory.check_model_fits(9, scene.cloth.spring_count, 1, cpu)
    assert _memory.available_device_bytes(cpu) is None
    assert _memory.available_host_bytes() is None or _memory.available_host_bytes() > 0


def test_model_building_checks_first(monkeypatch):
    """Model.from_scenes asks before its first device array: with 1 kB free it refuses."""
    from warp_cloth.model import Model

    scene = wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1))
    monkeypatch.setattr(_memory, "available_host_bytes", lambda: 1000)
    with pytest.raises(ConfigurationError, match="a Model of 2 world"):
        Model.from_scenes([scene, scene], "cpu")
    with pytest.raises(ConfigurationError, match=r"Cloth.grid\(nx=30, ny=30\)"):
        wc.Cloth.grid(nx=30, ny=30, spacing=0.1)
