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
SPREAD_SEED = [8]
"""A 1-world coarse-pants Spread seed (``reset(seed=[8])``) that round 5's LiftAndLay (swept at once) ended at coverage
0.53. (Round 6's seed 4, coverage 0.65 swept at once, is one the adaptive hold lays at 0.79: it sweeps after 15 steps,
its waist facing within 21 degrees, and it lands turned 32 degrees.)"""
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


class HandMadeEnv:
    """What LiftAndLay reads of an environment, its particles moved by hand: three worlds of four-point "pants" (the
    key points alone: left leg, waist left, right leg, waist right; the legs held), 0.7 m from legs to waist.

    Each ``advance`` moves the pickers where the actions say (the held legs with them) and hangs the waist corners
    0.6 m below the grasps' middle, the waist turned ``turn[w]`` degrees about the vertical, pushed ``swing[w]``
    sideways one step and back the next (a step's displacement 2 x swing[w] [m]), as a swinging garment's free key
    points would be. ``elapsed`` is the environment's; ``restart(w)`` starts world w's episode again (an autoreset)."""

    def __init__(self, worlds=3):
        from types import SimpleNamespace as Bag

        self.flat = flat = np.array([[-0.1, -0.35, 0.0], [-0.15, 0.35, 0.0], [0.1, -0.35, 0.0], [0.15, 0.35, 0.0]])
        self.num_envs = worlds
        self.action_space = Bag(shape=(worlds, 2, 4))
        self.observer = Bag(keypoint_indices=np.arange(4))
        self.task = Bag(garment="pants", scale=0.5)
        self.cloths = [Bag(positions=flat, material=Bag(thickness=0.001)) for _ in range(worlds)]
        self.episodes = [{"hold": np.array([0, 2])} for _ in range(worlds)]
        self.pickers = Bag(position=np.stack([flat[[0, 2]]] * worlds))
        self.x = np.stack([flat] * worlds)
        self.sim = Bag(positions=lambda: self.x.reshape(-1, 3).copy())
        self.elapsed = np.zeros(worlds, dtype=np.int64)
        self.swing, self.turn = np.zeros(worlds), np.zeros(worlds)
        self.steps = 0

    def advance(self, actions):
        self.pickers.position = actions[:, :, :3].copy()
        self.x[:, [0, 2]] = self.pickers.position
        self.steps += 1
        side = (1.0 if self.steps % 2 == 0 else -1.0) * self.swing
        below = self.pickers.position.mean(axis=1) + np.stack([side, 0.0 * side, np.full_like(side, -0.6)], axis=1)
        turn = np.radians(self.turn)
        half = 0.15 * np.stack([np.cos(turn), np.sin(turn), 0.0 * turn], axis=1)
        self.x[:, 1], self.x[:, 3] = below - half, below + half
        self.elapsed += 1

    def restart(self, w):
        self.x[w], self.pickers.position[w], self.elapsed[w] = self.flat, self.flat[[0, 2]], 0


def test_the_adaptive_hold_sweeps_each_world_after_a_swing_period_once_its_waist_faces_the_sweep_and_swings_little():
    env = HandMadeEnv()
    policy = regrasp.LiftAndLay(env)
    lift, cap, sweep, release = policy.SCHEDULE["pants"]
    least = policy.period_steps(0.7)  # a swing period of a 0.7 m garment: 2 pi sqrt(0.7 / 9.81) = 1.68 s, 11 steps
    assert least == 11 < cap
    limit = policy.SETTLED * 0.7  # [m] a step
    env.swing[0] = 0.6 * limit  # world 0 swings 1.2 x limit a step; world 1 hangs still, facing; world 2 turned 40
    env.turn[2] = 40.0
    calm, restart = lift + least + 2, 2  # world 0 calms from step lift + 13; world 1 starts again at step 2
    heights, steps = [], 2 + lift + cap + sweep + release
    for step in range(steps):
        if step == restart:
            env.restart(1)
        actions = policy()
        heights.append(actions[:, 0, 2].copy())
        if step + 1 == calm:
            env.swing[0] = 0.1 * limit  # this step moves 0.7 x limit, the next ones 0.2 x limit
        env.advance(actions)
    heights = np.array(heights)
    top = heights[lift, 0]
    # World 0: at the top while its waist moved 1.2 x limit a step; swept as soon as it is seen moving less.
    assert policy.holds[0] == least + 2 and policy.lengths[0] == lift + least + 2 + sweep + release
    assert (heights[lift - 1:lift + least + 2, 0] == top).all() and heights[lift + least + 2, 0] < top
    # World 1 (its own episode, two steps behind): still and facing, so swept after one swing period.
    assert policy.holds[1] == least and policy.lengths[1] == lift + least + sweep + release
    assert (heights[restart + lift - 1:restart + lift + least, 1] == top).all()
    assert heights[restart + lift + least, 1] < top
    # World 2: still but turned 40 degrees (more than FACING): held the cap, then swept.
    assert policy.holds[2] == cap and heights[lift + cap - 1, 2] == top > heights[lift + cap, 2]


HEAVY_PANTS = {**COARSE_PANTS, "material": "denim", "size_range": (1.2, 1.2), "stiffness_range": (2.0, 2.0)}
HEAVY_SEED = 0
"""A 1-world coarse-pants Spread seed (``reset(seed=[0])``) at the heavy end of the randomised ranges (denim, 1.2 x
the size, 2 x the stiffness) that round 6's fixed 8-step hold ended at coverage 0.73 (the adaptive hold: 13 steps,
1.05)."""


@pytest.mark.parametrize(("policy", "lays_flat"), [(regrasp.LiftAndLay, True), (scripted.HeldCount, False)])
def test_heavy_stiff_pants_are_laid_flat_by_the_adaptive_hold_where_the_fixed_count_fails(policy, lays_flat):
    env = wc.envs.make("Spread", 1, device="cpu", max_episode_steps=scripted.steps_of("Spread", "pants"),
                       **HEAVY_PANTS)
    env.reset(seed=[HEAVY_SEED])
    agent = policy(env)
    infos = run(env, agent, 4)
    while env.elapsed[0] < agent.lengths[0] or agent.lengths[0] == 0:  # to the policy's own end (it lets go)
        _, _, _, _, infos = env.step(agent())
    assert agent.holds[0] != 8 if lays_flat else agent.holds[0] == 8
    fraction = covered_fraction(env.cloths[0], env.sim.positions(0))
    assert fraction == pytest.approx(infos["coverage"][0], abs=0.03)
    assert (fraction >= 0.8) == lays_flat and bool(infos["success"][0]) == lays_flat
    assert (env.pickers.held[0] < 0).all()
