"""The pants baselines: a seeded Spread and a seeded ClothFlatten episode that round 5's scripts failed on are
laid out flat, and the same policies with their pants fixes taken out fail on them again.

Spread: pants held by their legs hang from one point of each leg, so the body turns and sways; swept down at
once (round 5) it landed half turned, its waist across the legs. ClothFlatten: a pick takes the highest
particle within reach, seldom the key point itself, and round 5 carried that particle to the key point's
place, pulling exposed key points first. The checks recompute the covered area by sampling the triangles
(``covered_fraction``) and the waist's angle to the legs from the particles, not only the task's success flag.
Coarse pants (0.05 m spacing) keep each episode to a few seconds.
"""

import numpy as np
import pytest
from test_envs_policies import covered_fraction, run

import warp_cloth as wc
from warp_cloth.envs import regrasp, scripted

COARSE_PANTS = {"garment": "pants", "spacing": 0.05}
SPREAD_SEED = 4
"""A 1-world coarse-pants Spread seed that round 5's LiftAndLay (swept at once) ended at coverage 0.65."""
FLATTEN_SEED = 1
"""A 1-world coarse-pants ClothFlatten seed that round 5's CornerPulls (exposed first, the key point's place)
ended at coverage 0.58."""


class SweptAtOnce(regrasp.LiftAndLay):
    """Broken on purpose: pants are swept down as soon as they are lifted (round 5's schedule), then lie still."""

    SCHEDULE = {**regrasp.LiftAndLay.SCHEDULE, "pants": regrasp.LiftAndLay.SCHEDULE["towel"]}  # noqa: RUF012


class KeyPointPlaces(scripted.CornerPulls):
    """Broken on purpose: round 5's rule on pants (exposed key points first, each pick to the key point's place)."""

    OWN_PLACE = {"towel": False, "shirt": False, "pants": False}  # noqa: RUF012 (a test double)


def waist_angle(env, world=0) -> float:
    """The angle [degrees] between the waist (waist_left to waist_right) and the legs (left_leg to right_leg) seen
    from above: near 0 for pants laid flat either side up."""
    x = env.sim.positions(world).astype(np.float64)
    left_leg, waist_left, right_leg, waist_right = x[env.cloths[world].indices(
        ["left_leg", "waist_left", "right_leg", "waist_right"])][:, :2]
    waist, legs = waist_right - waist_left, right_leg - left_leg
    cosine = waist @ legs / (np.linalg.norm(waist) * np.linalg.norm(legs))
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


@pytest.mark.parametrize(("policy", "lays_flat"), [(regrasp.LiftAndLay, True), (SweptAtOnce, False)])
def test_spread_lays_pants_flat_once_they_hang_still(policy, lays_flat):
    assert scripted.POLICIES["Spread"] is regrasp.LiftAndLay
    steps = scripted.steps_of("Spread", "pants")
    env = wc.envs.make("Spread", 1, device="cpu", max_episode_steps=steps, **COARSE_PANTS)
    env.reset(seed=SPREAD_SEED)
    infos = run(env, policy(env), steps)
    fraction = covered_fraction(env.cloths[0], env.sim.positions(0))
    assert fraction == pytest.approx(infos["coverage"][0], abs=0.03)
    assert (fraction >= 0.8) == lays_flat and bool(infos["success"][0]) == lays_flat
    assert (waist_angle(env) < 30.0) == lays_flat  # swept at once, the waist lands across the legs
    assert (env.pickers.held[0] < 0).all()


@pytest.mark.parametrize(("policy", "flattens"), [(scripted.CornerPulls, True), (KeyPointPlaces, False)])
def test_corner_pulls_flatten_pants_by_carrying_what_they_pick_to_its_own_place(policy, flattens):
    env = wc.envs.make("ClothFlatten", 1, device="cpu", action="pick_place", variations=1, **COARSE_PANTS)
    env.reset(seed=FLATTEN_SEED)
    assert covered_fraction(env.cloths[0], env.task._pool[0][0]) < 0.8  # crumpled
    infos = run(env, policy(env), scripted.STEPS["ClothFlatten"])
    fraction = covered_fraction(env.cloths[0], env.sim.positions(0))
    assert fraction == pytest.approx(infos["coverage"][0], abs=0.03)
    assert (fraction >= 0.8) == flattens and bool(infos["success"][0]) == flattens
