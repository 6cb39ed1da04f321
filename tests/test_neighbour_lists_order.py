"""Listed contacts are summed in a canonical order (each particle's lists sorted by index), so a run's
result depends only on which contacts there are: not on when the lists were built, how wide their
margin is, how soon they are rebuilt, or how wide the build's hash cells are."""

import dataclasses

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth import collision


def _crumpled_run(monkeypatch, steps=90, self_collision=True, **constants):
    """A 10 x 8 sheet folded onto itself on the ground and kicked, run ``steps`` steps of 1 ms with
    collision constants changed as given; returns (positions, velocities, list builds, Simulator)."""
    for name, value in constants.items():
        monkeypatch.setattr(collision, name, value)
    cloth = wc.Cloth.grid(nx=10, ny=8, spacing=0.02, plane="xy",
                          material=dataclasses.replace(wc.materials.SEED_TABLE_I, thickness=0.004))
    sim = wc.Simulator(wc.Scene(cloth, ground=True), dt=1e-3, device="cpu", self_collision=self_collision,
                       self_collision_triangles=True, self_collision_triangle_search="grid")
    x = cloth.positions.copy()
    top = x[:, 1] > 0.5 * x[:, 1].max()
    x[top, 1] = x[:, 1].max() - x[top, 1]
    x[top, 0] += 0.3 * 0.02
    x[:, 2] = np.where(top, 0.0055, 0.002)
    sim.set_positions(x)
    sim.set_velocities(np.random.default_rng(5).normal(0.0, 0.6, x.shape))
    for _ in range(steps // 3):
        sim.step(3)
    counts = sim.contacts.neighbour_counts()
    return sim.positions(), sim.velocities(), None if counts is None else counts["builds"], sim


@pytest.mark.parametrize("constants", [
    {"MARGIN_EDGES": 1.0},  # wider lists, fewer builds
    {"MARGIN_THICKNESSES": 0.5, "MARGIN_EDGES": 0.1, "NEIGHBOUR_TRIGGER": 0.3},  # narrow lists, many builds
    {"LIST_CELL_RADII": 1.0},  # other cells: candidates found in another order
])
def test_the_result_does_not_depend_on_the_lists_schedule(constants, monkeypatch):
    x0, v0, builds0, _ = _crumpled_run(monkeypatch)
    assert builds0 >= 3  # the lists were rebuilt as the sheet moved
    without, _, _, _ = _crumpled_run(monkeypatch, self_collision=False)
    assert np.abs(without - x0).max() > 1e-3  # self-contact shaped the run
    with monkeypatch.context() as changed:
        x1, v1, builds1, _ = _crumpled_run(changed, **constants)
    if "LIST_CELL_RADII" not in constants:
        assert builds1 != builds0  # another schedule of builds
    np.testing.assert_array_equal(x1, x0)
    np.testing.assert_array_equal(v1, v0)


def test_each_list_is_sorted_by_index(monkeypatch):
    _, _, _, sim = _crumpled_run(monkeypatch, steps=30)
    lists = sim.contacts.lists
    for ids_name, count_name, capacity in (("pairs", "pair_count", lists.pair_capacity),
                                           ("faces", "face_count", lists.face_capacity)):
        ids = getattr(lists, ids_name).numpy().reshape(-1, capacity)
        counts = getattr(lists, count_name).numpy()
        assert counts.sum() > 20
        for i, count in enumerate(counts):
            listed = ids[i, :count]
            assert np.all(np.diff(listed) > 0), (ids_name, i, listed)
