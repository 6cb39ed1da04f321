"""ClothFold's measures of every world at once (rewards.fold_measures_worlds, ClothFold.measure_worlds) against
``fold_measures`` world by world: equal bitwise, as the env's results must stay."""

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.envs.garments import mirror_groups
from warp_cloth.envs.rewards import fold_groups, fold_measures, fold_measures_worlds


@pytest.mark.parametrize("lattice", [(8, 5), (11, 11), (40, 40), (3, 7)])
def test_all_worlds_at_once_equal_world_by_world(lattice):
    nx, ny = lattice
    rng = np.random.default_rng(nx * ny)
    worlds = 64
    x = rng.normal(scale=0.2, size=(worlds, nx * ny, 3)).astype(np.float32).astype(np.float64)
    start = rng.normal(scale=0.2, size=(worlds, nx * ny, 3))
    groups = fold_groups(nx, ny)
    got = fold_measures_worlds(x, start, groups)
    for w in range(worlds):
        want = fold_measures(x[w], start[w], groups)
        assert {k: got[k][w] for k in want} == want, w


def test_a_garments_mirror_groups():
    env = wc.envs.make("ClothFold", 3, garment="shirt", seed=2)
    env.reset(seed=2)
    cloth = env.cloths[0]
    groups = mirror_groups(cloth)
    rng = np.random.default_rng(1)
    x = cloth.positions[None] + rng.normal(scale=0.05, size=(5, cloth.particle_count, 3))
    got = fold_measures_worlds(x, np.repeat(cloth.positions[None], 5, axis=0), groups)
    for w in range(5):
        assert {k: got[k][w] for k in got} == fold_measures(x[w], cloth.positions, groups)
    env.close()


def test_the_env_measures_every_world_as_its_own_measure(device):
    env = wc.envs.make("ClothFold", 4, device=device, width=0.2, height=0.2, spacing=0.04, seed=3)
    env.reset(seed=3)
    env.action_space.seed(3)
    _, rewards, _, _, infos = env.step(env.action_space.sample())
    x = env.sim.positions().astype(np.float64).reshape(4, -1, 3)
    for w in range(4):
        want = env.task.measure(x[w], env.episodes[w])
        assert rewards[w] == want["performance"] and infos["group_distance"][w] == want["group_distance"]
        assert infos["fixation_distance"][w] == want["fixation_distance"]
    assert len(set(rewards.tolist())) == 4
    env.close()
