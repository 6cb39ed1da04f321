"""Unfold's key point regrasp on shirts: a seeded crumple the old script failed on is unfolded by the shoulders,
and the same policy with its swinging-garment fixes taken out fails on it again.

The old script (round 4) dropped the garment onto the new grasp at every hand-over, so it swung 0.1-0.3 m a
step and the free picker missed the swinging shoulder, and it gave up after two key point regrasps. The
checks read the grasps and the particles (``hung_by_shoulders`` recomputes the hang from them), not only the
task's success flag. Coarse shirts (0.06 m spacing) keep each episode to a few seconds.
"""

import numpy as np
import pytest
from test_envs_policies import COARSE_SHIRT, hung_by_shoulders, run

import warp_cloth as wc
from warp_cloth.envs import regrasp, scripted

FAILED_BEFORE = 1
"""A coarse-shirt seed on which round 4's KeyPointRegrasp (ATTEMPTS 3 in two regrasps, abrupt hand-overs, aimed
where the shoulder was) ended holding one shoulder and a hem: ``width_ratio`` 0.7, not at the top."""


class AbruptHandOvers(regrasp.KeyPointRegrasp):
    """Broken on purpose: the holder lets go where it is, so the garment drops onto the new grasp and swings."""

    GENTLE = {"towel": False, "shirt": False, "pants": False}  # noqa: RUF012 (a test double)


@pytest.fixture(scope="module")
def env():
    return wc.envs.make("Unfold", 1, device="cpu", **COARSE_SHIRT)


def test_the_key_point_regrasp_unfolds_a_seeded_shirt_that_the_old_script_failed_on(env):
    assert scripted.POLICIES["Unfold"] is regrasp.KeyPointRegrasp
    env.reset(seed=FAILED_BEFORE)
    infos = run(env, regrasp.KeyPointRegrasp(env), scripted.STEPS["Unfold"])
    assert hung_by_shoulders(env) and infos["success"][0]
    x = env.sim.positions(0).astype(np.float64)
    held = env.pickers.held[0]
    assert np.all(x[held, 2] >= x[:, 2].max() - 0.01)  # the two grasps are the top of the hang (within 1 cm)


def test_without_the_gentle_hand_over_the_same_shirt_is_not_unfolded(env):
    env.reset(seed=FAILED_BEFORE)
    infos = run(env, AbruptHandOvers(env), scripted.STEPS["Unfold"])
    assert not hung_by_shoulders(env) and not infos["success"][0]

