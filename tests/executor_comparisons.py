"""Test helpers comparing work done in process with the same work through an executor (Ray, worker processes)."""

import numpy as np

import warp_cloth as wc
from warp_cloth import dataset
from warp_cloth.experiments import two_corner_scene
from warp_cloth.vision.fitting import _scaled

__all__ = ["fits_in_process_and_through", "read_database", "same_databases"]

FIT_BASE = wc.Material(density=0.2, k_structural=3.0, k_shear=0.3, k_bending=0.03, d_structural=0.02,
                       d_shear=0.002, d_bending=0.0002, air_damping=0.5, thickness=0.002)
"""A soft cloth whose stiffness a two-corner hang shows well (the fits' starting material)."""


def read_database(directory) -> dict:
    """File name -> (grasp, material, points (n, 3), depth image) of every entry in ``directory``'s index."""
    out = {}
    for entry in dataset._read_index(directory):
        with np.load(directory / entry["file"]) as data:
            out[entry["file"]] = (entry["grasp"], entry["material"], data["points"].copy(), data["depth"].copy())
    return out


def same_databases(a: dict, b: dict) -> None:
    """Assert two ``read_database`` results hold the same files, grasps, materials and arrays, bit for bit."""
    assert a.keys() == b.keys()
    for key in a:
        assert a[key][:2] == b[key][:2]
        assert np.array_equal(a[key][2], b[key][2]) and np.array_equal(a[key][3], b[key][3])


def fits_in_process_and_through(executor, *, duration: float, points: int):
    """``fit_material`` of a two-corner hang at 1.5x FIT_BASE's stiffness, seen after ``duration`` [s]: run in
    process and through ``executor`` with the same batches (2 scales each); returns both MaterialFits."""
    sim = wc.Simulator(two_corner_scene(_scaled(FIT_BASE, "stiffness", 1.5)), dt=1e-3, device="cpu",
                       strain_limit=None)
    sim.run(duration)
    options = {"duration": duration, "device": "cpu", "strain_limit": None, "rounds": 2, "points": points,
               "batch_size": 2}
    here = wc.vision.fit_material(two_corner_scene, FIT_BASE, sim.positions(), **options)
    there = wc.vision.fit_material(two_corner_scene, FIT_BASE, sim.positions(), executor=executor, **options)
    return here, there
