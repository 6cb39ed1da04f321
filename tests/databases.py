"""Test helpers for comparing two databases `wc.dataset.generate` wrote (in process and through an executor)."""

import numpy as np

from warp_cloth import dataset

__all__ = ["read_database", "same_databases"]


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
