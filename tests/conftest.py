"""Shared test helpers: the cuda marker, the `device` fixture, one-spring scenes and the seed hanging scene."""

import os

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc

wp.config.quiet = True
wp.config.log_level = wp.LOG_WARNING
wp.init()


def _device_params() -> list:
    """The CPU always; each CUDA device present, marked ``cuda`` so `pytest -m cuda` on a GPU selects it."""
    cuda = [pytest.param(d.alias, marks=pytest.mark.cuda, id=d.alias) for d in wp.get_cuda_devices()]
    return [pytest.param("cpu", id="cpu"), *cuda]


DEVICE_PARAMS = _device_params()


@pytest.fixture(params=DEVICE_PARAMS)
def device(request) -> str:
    """The device a device-agnostic test runs on: write the test once, it runs on every device present."""
    return request.param


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject's default): one worker a core, at most four. Each worker compiles the kernels it
    needs when the cache is cold, and Warp's CPU kernels run on one thread, so more cores than that buy little."""
    return max(1, min(4, os.cpu_count() or 1))


def pytest_configure(config):
    config.addinivalue_line("markers", "cuda: needs a CUDA device (run with `pytest -m cuda` on a GPU machine)")


def devices_missing(items, cuda_aliases) -> list:
    """The CUDA aliases no collected test runs on (``items``: pytest items; a test on ``device`` has it in
    its callspec). Empty when the fixture covers every CUDA device present."""
    seen = {item.callspec.params.get("device") for item in items if hasattr(item, "callspec")}
    return [alias for alias in cuda_aliases if alias not in seen]


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Before `-m` deselects anything: with CUDA present, every CUDA device must have device tests, or the
    GPU run would silently test nothing the CPU run did not."""
    if not any(hasattr(item, "callspec") and "device" in item.callspec.params for item in items):
        return  # a selection without device tests (one file, one test)
    missing = devices_missing(items, [d.alias for d in wp.get_cuda_devices()])
    if missing:
        raise pytest.UsageError(f"CUDA devices {missing} are present but the device fixture offers no test on "
                                "them: tests/conftest.py's _device_params must list every CUDA device")


def assert_same_run(actual, expected, device, *, contact_sums: bool = False) -> None:
    """Two runs that must agree: to the bit, except on CUDA with ``contact_sums`` (self-collision), where
    atomic sums of contact pushes may add in another order (within 1e-4 m, as test_batch's CUDA test)."""
    if contact_sums and wp.get_device(device).is_cuda:
        np.testing.assert_allclose(actual, expected, atol=1e-4)
    else:
        np.testing.assert_array_equal(actual, expected)


def spring_material(k=10.0, d=0.0, density=1.0, air_damping=0.0):
    """A material whose every spring type has stiffness k [N/m] and damping d [N s/m]."""
    return wc.Material(density=density, k_structural=k, k_shear=k, k_bending=k, d_structural=d,
                       d_shear=d, d_bending=d, air_damping=air_damping, thickness=0.002)


def single_spring_scene(*, mass=0.1, k=10.0, rest=0.5, stretch=0.05, damping=0.0):
    """Particle 0 pinned at the origin, particle 1 free at rest + stretch along x; no gravity."""
    cloth = wc.Cloth(
        [[0.0, 0.0, 0.0], [rest, 0.0, 0.0]],
        springs={"structural": [[0, 1]]},
        masses=[mass, mass],
        material=spring_material(k=k, d=damping),
    )
    scene = wc.Scene(cloth, gravity=(0.0, 0.0, 0.0))
    scene.pin([0])
    return scene, np.array([[0.0, 0.0, 0.0], [rest + stretch, 0.0, 0.0]], dtype=np.float32)


@pytest.fixture
def seed_hanging_scene():
    cloth = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, material=wc.materials.SEED_TABLE_I,
                          origin=(0, 0, 1.0), plane="xz")
    scene = wc.Scene(cloth, gravity=(0, 0, -9.81), ground=True)
    scene.pin([0])
    return scene
