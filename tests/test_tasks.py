"""Hang, Spread and Fold run end to end with UR5 arms and produce their metrics."""

from types import SimpleNamespace

import numpy as np
import pytest

import warp_cloth as wc


def _towel():
    return wc.garments.towel(0.3, 0.3, 0.05, material=wc.materials.SEED_TABLE_I)


def test_hang_lifts_a_corner_clear_of_the_table(device):
    result = wc.tasks.Hang(_towel(), height=0.5).run(dt=1e-3, device=device)
    m = result.metrics
    assert m["cleared_table"] is True
    # hung by a corner, the towel is about a (limited) diagonal tall and narrow
    assert 0.3 < m["hang_height"] <= 1.1 * 0.3 * np.sqrt(2) + 0.01
    assert m["hang_width"] < 0.3
    assert m["max_strain"] <= 0.1 + 1e-3


def test_spread_pulls_a_slack_towel_out_flat(device):
    towel = _towel()
    slack = towel.positions * np.array([0.6, 1.0, 1.0], dtype=np.float32) + np.float32([0.06, 0.0, 0.0])
    task = wc.tasks.Spread(towel, start_positions=slack)
    before = wc.tasks.coverage(task.cloth, task.start_positions) / task.flat_area
    result = task.run(dt=1e-3, device=device)
    assert before == pytest.approx(0.6, abs=0.05)
    assert result.metrics["coverage"] > 0.8
    assert result.metrics["coverage"] > before + 0.2


def test_fold_brings_the_matched_particles_within_ten_percent_of_the_side(device):
    result = wc.tasks.Fold(_towel()).run(dt=1e-3, device=device)
    assert result.metrics["fold_error"] < 0.10


def test_fold_error_scores_a_flat_towel_far_from_a_folded_one():
    task = wc.tasks.Fold(_towel())
    lattice = task.cloth.lattice
    nx, ny = lattice.nx, lattice.ny
    assert (nx, ny) == (7, 7)

    def score(positions):
        return task.metrics(SimpleNamespace(positions=lambda world=0: positions))["fold_error"]

    flat = task.cloth.positions.astype(np.float64)
    # flat, row r of the moving half lies (ny - 1 - 2 r) spacings from its mirror row: rows 0..2 at
    # 6, 4 and 2 spacings, a mean of 4 over the side's 6 spacings
    assert score(flat) == pytest.approx(4 / 6, rel=1e-6)
    # folded: each moving row lies on its mirror row, 4 mm above it: 4 mm over the 0.3 m side
    rows = flat.reshape(ny, nx, 3).copy()
    half = ny // 2
    rows[:half] = rows[::-1][:half] + [0.0, 0.0, 0.004]
    assert score(rows.reshape(-1, 3)) == pytest.approx(0.004 / 0.3, rel=1e-6)


def test_coverage_of_a_flat_lattice_is_its_area():
    towel = _towel()
    assert wc.tasks.coverage(towel, towel.positions) == pytest.approx(0.09, rel=0.03)


def test_task_input_is_checked():
    with pytest.raises(ValueError, match="no point named 'collar'"):
        wc.tasks.Hang(_towel(), grasp="collar")
    with pytest.raises(ValueError, match="lattice"):
        mesh_like = wc.Cloth(_towel().positions, springs=_towel().springs, faces=_towel().faces)
        wc.tasks.Fold(mesh_like)
    with pytest.raises(ValueError, match="already"):
        wc.tasks.Spread(_towel())  # flat already: nothing to spread
    with pytest.raises(ValueError, match="start_positions"):
        wc.tasks.Hang(_towel(), start_positions=np.zeros((3, 3)))
