"""Every world's coverage measures in four launches (warp_cloth.envs.scoring, kernels/coverage.py) against the
numpy functions they replace, world by world: SoftGym's ``rewards.covered_area`` and ``wc.tasks.coverage``.

The kernels repeat the numpy arithmetic, so the values must be equal, not close: flat, folded and crumpled
states, grid points on the faces' edges (a flat towel's diagonals), several worlds of different sizes and
states in one call, and the worlds the kernels hand back to numpy.
"""

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth.envs.garments import build, spacing_of
from warp_cloth.envs.rewards import covered_area
from warp_cloth.envs.scoring import WorldScores
from warp_cloth.envs.tasks import Task
from warp_cloth.kernels import coverage as kernels
from warp_cloth.materials import PRESETS
from warp_cloth.tasks import coverage

# The test kernels below call kernels/coverage's and kernels/pickers' functions, which compile into this module
# under its options: no FMA contraction, as those modules set, or CUDA's fused multiply-adds change numpy's bits.
wp.set_module_options({"fuse_fp": False})


def _folded(flat: np.ndarray) -> np.ndarray:
    """The left half laid over the right one, 1 cm up (SoftGym's fold, done by hand)."""
    x = flat.copy()
    middle = 0.5 * (x[:, 0].min() + x[:, 0].max())
    left = x[:, 0] < middle - 1e-9
    x[left, 0] = 2.0 * middle - x[left, 0]
    x[left, 2] += 0.01
    return x


def _crumpled(flat: np.ndarray, rng) -> np.ndarray:
    """Pulled towards a random point, twisted and shaken: faces overlap and turn over."""
    centre = flat.mean(axis=0) + rng.normal(scale=0.03, size=3)
    x = centre + (flat - centre) * rng.uniform(0.3, 0.8, size=(len(flat), 1))
    angle = 4.0 * np.linalg.norm(x[:, :2] - centre[:2], axis=1)
    c, s = np.cos(angle), np.sin(angle)
    d = x[:, :2] - centre[:2]
    x[:, :2] = centre[:2] + np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1)
    return x + rng.normal(scale=0.004, size=x.shape)


def _scores_and_reference(cloths, states, device):
    sim = wc.Simulator([Task.scene(c) for c in cloths], device=device, integrator="xpbd", dt=1.0 / 240.0)
    sim.state.x.assign(np.concatenate(states).astype(np.float32))
    scorer = WorldScores(sim, cloths, radii=[spacing_of(c) for c in cloths])
    got = scorer.scores()
    x = sim.positions().astype(np.float64).reshape(len(cloths), -1, 3)  # what the env's numpy path reads
    want = {"covered_area": [covered_area(x[w], spacing_of(c)) for w, c in enumerate(cloths)],
            "coverage": [coverage(c, x[w]) for w, c in enumerate(cloths)]}
    return scorer, got, want


@pytest.mark.parametrize("garment", ["towel", "shirt", "pants"])
def test_every_world_equals_the_numpy_functions_bitwise(garment, device):
    rng = np.random.default_rng(3)
    sizes = [1.0, 0.8, 1.25, 1.0, 0.9]  # each world its own cell and radius
    cloths = [build(garment, 0.3 * f, 0.3 * f, 0.03 * f, PRESETS["cotton"]) for f in sizes]
    flat = [c.positions.astype(np.float64) for c in cloths]
    turned = flat[3] @ np.array([[np.cos(0.6), np.sin(0.6), 0.0], [-np.sin(0.6), np.cos(0.6), 0.0], [0, 0, 1]])
    states = [flat[0], _folded(flat[1]), _crumpled(flat[2], rng), turned, _crumpled(flat[4], rng)]
    scorer, got, want = _scores_and_reference(cloths, states, device)
    assert scorer.host_worlds == 0  # the kernels did every world
    for name in ("covered_area", "coverage"):
        assert got[name].tolist() == want[name], name
    # the states differ, so a mix-up of worlds would show: folded and crumpled cover less than their flat cloth
    for w in (1, 2, 4):
        assert got["coverage"][w] < 0.8 * coverage(cloths[w], flat[w])


def test_known_areas_of_a_flat_and_a_folded_towel(device):
    cloth = build("towel", 0.3, 0.3, 0.03, PRESETS["cotton"])  # 11 x 11 particles, 0.3 m x 0.3 m
    flat = cloth.positions.astype(np.float64)
    _, got, _ = _scores_and_reference([cloth, cloth], [flat, _folded(flat)], device)
    assert got["coverage"][0] == pytest.approx(0.09, rel=0.03)
    assert got["coverage"][1] == pytest.approx(0.045, rel=0.03)  # the right half, from the middle column on
    # SoftGym's grid is the box cut into 100 x 100 cells; a flat towel marks them all
    assert got["covered_area"][0] == pytest.approx(0.09, rel=1e-6)


def test_repeated_calls_start_clean(device):
    """The kernels clear their cells and boxes as they go: a second call, after the state changed, is the
    numpy value of the new state (not the union with the old one)."""
    cloth = build("towel", 0.3, 0.3, 0.03, PRESETS["cotton"])
    flat = cloth.positions.astype(np.float64)
    sim = wc.Simulator([Task.scene(cloth)], device=device, integrator="xpbd", dt=1.0 / 240.0)
    scorer = WorldScores(sim, [cloth], radii=[spacing_of(cloth)])
    for state in (flat, _folded(flat), flat * [0.5, 0.5, 1.0]):
        sim.state.x.assign(state.astype(np.float32))
        x = sim.positions().astype(np.float64)
        got = scorer.scores()
        assert got["coverage"][0] == coverage(cloth, x)
        assert got["covered_area"][0] == covered_area(x, spacing_of(cloth))


@pytest.mark.filterwarnings("ignore:invalid value encountered in cast")  # numpy's covered_area on a flat box
def test_worlds_the_kernels_cannot_grid_go_to_numpy(device):
    """A particle flung 50 m away (a point grid beyond the capacity) and a towel on edge (a flat box:
    SoftGym's span 0) are scored by the numpy functions; the world between them by the kernels."""
    cloth = build("towel", 0.3, 0.3, 0.03, PRESETS["cotton"])
    flat = cloth.positions.astype(np.float64)
    flung = flat.copy()
    flung[5] += [50.0, 0.0, 0.0]
    edge = flat.copy()
    edge[:, 1] = 0.0  # every particle on the line y = 0
    scorer, got, want = _scores_and_reference([cloth] * 3, [flung, flat, edge], device)
    assert scorer.host_worlds == 2  # flung: the faces' point grid; edge: SoftGym's grid
    for name in ("covered_area", "coverage"):
        assert got[name].tolist() == want[name], name


def test_covered_area_needs_radii(device):
    cloth = build("towel", 0.3, 0.3, 0.03, PRESETS["cotton"])
    sim = wc.Simulator([Task.scene(cloth)], device=device, integrator="xpbd", dt=1.0 / 240.0)
    scorer = WorldScores(sim, [cloth])
    assert scorer.scores(["coverage"])["coverage"][0] == coverage(cloth, sim.positions().astype(np.float64))
    with pytest.raises(wc.ConfigurationError, match="names"):
        scorer.scores(["covered_area"])
    with pytest.raises(wc.ConfigurationError, match="cloths"):
        WorldScores(sim, [cloth, cloth])


@wp.kernel
def _grid_points(low: wp.array(dtype=wp.float64), high: wp.array(dtype=wp.float64), cell: wp.array(dtype=wp.float64),
                 probe: wp.array(dtype=wp.float64), points: wp.array2d(dtype=wp.float64),
                 counts: wp.array(dtype=int), below: wp.array2d(dtype=int)):
    row, i = wp.tid()
    count = int(kernels.point_count(low[row], high[row], cell[row]))
    if i == 0:
        counts[row] = count
        below[row, 0] = kernels.first_at_least(low[row], cell[row], count, probe[row], 0)
        below[row, 1] = kernels.first_at_least(low[row], cell[row], count, probe[row], 1)
    if i < count:
        points[row, i] = kernels.point_at(low[row], cell[row], i)


def test_grid_points_are_numpys_arange_and_searchsorted(device):
    """The kernels' grid points are ``np.arange(low, high + cell, cell) + 0.5 cell`` element for element
    (numpy fills low + i ((low + cell) - low), not low + i cell), and their search is np.searchsorted's,
    also for a probe exactly on a point."""
    rng = np.random.default_rng(5)
    rows = 300
    low = np.float32(rng.uniform(-2.0, 2.0, rows)).astype(np.float64)
    cell = 10.0 ** rng.uniform(-3.0, -1.5, rows)
    high = np.float32(low + rng.uniform(0.0, 0.3, rows)).astype(np.float64)
    want = [np.arange(a, b + h, h) + 0.5 * h for a, b, h in zip(low, high, cell, strict=True)]
    probe = np.array([w[rng.integers(len(w))] if k % 2 else rng.uniform(w[0], w[-1]) for k, w in enumerate(want)])
    size = max(len(w) for w in want)
    points = wp.zeros((rows, size), dtype=wp.float64, device=device)
    counts = wp.zeros(rows, dtype=int, device=device)
    below = wp.zeros((rows, 2), dtype=int, device=device)
    arrays = [wp.array(v, dtype=wp.float64, device=device) for v in (low, high, cell, probe)]
    wp.launch(_grid_points, (rows, size), inputs=arrays, outputs=[points, counts, below], device=device)
    points, counts, below = points.numpy(), counts.numpy(), below.numpy()
    for row, w in enumerate(want):
        assert counts[row] == len(w)
        assert points[row, :len(w)].tolist() == w.tolist()
        assert below[row].tolist() == [np.searchsorted(w, probe[row], "left"), np.searchsorted(w, probe[row], "right")]


@pytest.mark.parametrize("task", ["ClothFlatten", "Spread"])
def test_env_rewards_and_infos_are_the_numpy_measures(task, device):
    """The env scores through WorldScores; each world's reward and coverage are what the task's numpy
    measure gives for that world's particles."""
    env = wc.envs.make(task, 3, device=device, seed=4, width=0.2, height=0.2, spacing=0.04, variations=1,
                       size_range=(0.8, 1.2))
    env.reset(seed=4)
    env.action_space.seed(4)
    assert env.scorer is not None
    _, rewards, _, _, infos = env.step(env.action_space.sample())
    x = env.sim.positions().astype(np.float64).reshape(3, -1, 3)
    for w in range(3):
        want = env.task.measure(x[w], env.episodes[w])  # scores=None: the numpy functions
        assert rewards[w] == want["performance"] and infos["coverage"][w] == want["coverage"], w
    assert len(set(env.scorer.scores(["coverage"])["coverage"].tolist())) == 3  # three worlds, three sizes
    env.close()


def test_flat_measures_are_the_functions_remembered_per_cloth_and_rest_shape():
    from warp_cloth.envs.rewards import flat_measures

    towel = build("towel", 0.2, 0.2, 0.03, PRESETS["cotton"])
    flat = towel.positions.astype(np.float64)
    assert flat_measures(towel, 0.03) == (covered_area(flat, 0.03), coverage(towel, flat))
    assert flat_measures(towel, 0.03) == flat_measures(towel, 0.03)
    # the rest shape changed: measured again, not remembered
    towel.positions = towel.positions * np.float32(1.5)
    bigger = towel.positions.astype(np.float64)
    assert flat_measures(towel, 0.03) == (covered_area(bigger, 0.03), coverage(towel, bigger))
    assert flat_measures(towel, 0.03)[1] == pytest.approx(2.25 * coverage(towel, flat), rel=0.05)
