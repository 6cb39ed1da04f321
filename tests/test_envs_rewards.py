"""The environments' scores against SoftGym's formulas, written out again here in plain loops.

SoftGym (softgym/envs/cloth_flatten.py ``_get_current_covered_area``, cloth_fold.py
``compute_reward``, cloth_drop.py ``_get_current_dist``) is y-up; these tests use our z-up
positions, so its (x, z) is our (x, y). Hand-made flat, folded and crumpled states are scored
both ways.
"""

import numpy as np
import pytest

from warp_cloth.envs import rewards


def softgym_area_by_loops(positions, radius):
    """SoftGym's covered area, one particle and one cell at a time (its vectorized_range, spelled out)."""
    x = np.asarray(positions, dtype=np.float64)
    low_x, low_y = x[:, 0].min(), x[:, 1].min()
    span_x, span_y = (x[:, 0].max() - low_x) / 100.0, (x[:, 1].max() - low_y) / 100.0
    marked = set()
    for px, py in x[:, :2]:
        cells = []
        for offset, span in ((px - low_x, span_x), (py - low_y, span_y)):
            start = max(int(np.round((offset - radius) / span)), 0)
            stop = min(int(np.round((offset + radius) / span)), 100)
            # vectorized_range samples floor(k (stop - start) / N + start), k < N = max width + 1: the
            # integers start .. stop - 1, or start alone when stop == start.
            cells.append(list(range(start, stop)) or [start])
        for i in cells[0]:
            for j in cells[1]:
                marked.add(min(max(i * 100 + j, 0), 9999))
    return len(marked) * span_x * span_y


def flat_grid(nx, ny, spacing, z=0.0):
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))  # particle (i, j) = j nx + i
    return np.stack([i.reshape(-1) * spacing, j.reshape(-1) * spacing, np.full(nx * ny, z)], axis=1)


def folded(nx, ny, spacing):
    """SoftGym's ``ClothFoldEnv._set_to_folded``: group a laid on its mirror in group b, 0.05 m above."""
    x = flat_grid(nx, ny, spacing)
    grid = np.arange(nx * ny).reshape(ny, nx)
    a, b = grid[:, : nx // 2].reshape(-1), grid[:, ::-1][:, : nx // 2].reshape(-1)
    x[a] = x[b]
    x[a, 2] += 0.05
    return x


def crumpled(n, seed):
    return np.random.default_rng(seed).normal(scale=[0.05, 0.04, 0.01], size=(n, 3))


def test_a_flat_towel_covers_its_bounding_box_exactly():
    x = flat_grid(11, 7, 0.03)
    assert rewards.covered_area(x, 0.03) == pytest.approx(0.3 * 0.18, rel=1e-12)


@pytest.mark.parametrize("state", ["flat", "folded", "crumpled", "half_radius", "tiny_radius"])
def test_covered_area_is_softgyms(state):
    x, radius = {
        "flat": (flat_grid(9, 6, 0.025), 0.025),
        "folded": (folded(9, 6, 0.025), 0.025),
        "crumpled": (crumpled(80, 3), 0.0125),
        "half_radius": (flat_grid(9, 6, 0.025), 0.004),  # cells narrower than a particle's block: gaps
        "tiny_radius": (crumpled(80, 4), 0.0002),  # under half a cell: each particle marks its first cell only
    }[state]
    expected = softgym_area_by_loops(x, radius)
    assert rewards.covered_area(x, radius) == pytest.approx(expected, rel=1e-12)
    if state == "folded":  # half the towel lies on the other: about half the flat area
        assert rewards.covered_area(x, radius) < 0.6 * rewards.covered_area(flat_grid(9, 6, 0.025), radius)


def test_fold_measures_of_flat_folded_and_crumpled_states():
    nx, ny, s = 8, 5, 0.04
    flat = flat_grid(nx, ny, s)
    groups = rewards.fold_groups(nx, ny)
    # Flat: column i's mirror is column nx - 1 - i, (nx - 1 - 2 i) s away.
    expected_flat = np.mean([(nx - 1 - 2 * i) * s for _ in range(ny) for i in range(nx // 2)])
    measures = rewards.fold_measures(flat, flat, groups)
    assert measures["group_distance"] == pytest.approx(expected_flat, rel=1e-12)
    assert measures["fixation_distance"] == 0.0
    # SoftGym's folded state: the halves 0.05 m apart, group b unmoved.
    measures = rewards.fold_measures(folded(nx, ny, s), flat, groups)
    assert measures["group_distance"] == pytest.approx(0.05, rel=1e-12)
    assert measures["performance"] == pytest.approx(-0.05, rel=1e-12)
    # Crumpled: SoftGym's reward, -(mean |a - b| + 1.2 mean |b - b0|), summed particle by particle.
    x = crumpled(nx * ny, 7)
    grid = np.arange(nx * ny).reshape(ny, nx)
    pairs = [(grid[j, i], grid[j, nx - 1 - i]) for j in range(ny) for i in range(nx // 2)]
    group = sum(np.linalg.norm(x[a] - x[b]) for a, b in pairs) / len(pairs)
    fixation = sum(np.linalg.norm(x[b] - flat[b]) for _, b in pairs) / len(pairs)
    assert rewards.fold_measures(x, flat, groups)["performance"] == pytest.approx(-group - 1.2 * fixation, rel=1e-12)


def test_drop_distance_and_normalized_performance():
    target = flat_grid(6, 4, 0.05)
    assert rewards.drop_distance(target, target) == 0.0
    assert rewards.drop_distance(target + [0.0, 0.0, 0.3], target) == pytest.approx(0.3, rel=1e-12)
    x = crumpled(24, 1)
    assert rewards.drop_distance(x, target) == pytest.approx(
        sum(np.linalg.norm(p - q) for p, q in zip(x, target, strict=True)) / 24, rel=1e-12)
    # SoftGym: (p - p0) / (best - p0)
    assert rewards.normalized_performance(-0.1, -0.4, 0.0) == pytest.approx(0.75)
    assert rewards.normalized_performance(0.03, 0.02, 0.06) == pytest.approx(0.25)
