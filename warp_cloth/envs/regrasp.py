"""Scripted baselines of Unfold and Spread: the lowest-point regrasp, the key point regrasp, and lift-and-lay.

``LowestPoint`` (Unfold, picker actions), per world: picker 0 takes the crumple at the particle nearest its
middle seen from above and lifts it to ``task.hang_height``; then, up to ``REGRASPS`` times,
the free picker goes under the lowest particle and comes up to it picking (the first particle in
reach is the lowest), and
if the two held particles are not yet two of the task's targets it lifts its grasp beside the other
picker, which lets go; the garment now hangs from the new grasp. Once both hold targets, the new
grasp is lifted to the hang height and the two are drawn apart to ``SPREAD`` x their flat distance.
The script reads particle positions and which particles the pickers hold (ground truth, as a
scripted baseline may); the targets test stands in for a corner detector.

``KeyPointRegrasp`` (Unfold, picker actions; the default): LowestPoint's pick-up and lowest-point
regrasps (all five for a towel, one for a shirt or pants), then, while the grasps are not two
targets, the free picker regrasps the highest target not held (a shirt's shoulder, a waist corner
of pants) at its key point, aimed where the swinging point will be a step later; a shirt's and
pants' hand-overs carry the old grasp under the new one before letting go, so the garment does not
swing onto the new grasp; then the spread.

``LiftAndLay`` (Spread, picker actions): the held points are lifted to 1.1 x the garment's length
and drawn apart to ``SPREAD`` x their flat distance, then swept down and back so the hanging garment
is laid along the floor (as ClothDrop's LayDown), then let go; pants are held at the top until the key points show
them hanging still and facing the sweep.
"""

from __future__ import annotations

import contextlib
import math
from typing import ClassVar

import numpy as np

from .actions import PICKER_FRAMES
from .garments import spacing_of
from .vector import FRAME_TIME

GRAVITY = 9.81  # [m s^-2] the environments' scenes keep the Scene's default gravity

__all__ = ["KeyPointRegrasp", "LiftAndLay", "LowestPoint"]


class _Scripted:
    """A per-world generator of actions (P, 4), restarted when the world's episode starts (elapsed == 0)."""

    action = "picker"

    def __init__(self, env):
        self.env = env
        self.scripts = [None] * env.num_envs
        self.last = np.zeros(env.action_space.shape)

    def __call__(self) -> np.ndarray:
        env = self.env
        actions = np.zeros(env.action_space.shape)
        for w in range(env.num_envs):
            if env.elapsed[w] == 0 or self.scripts[w] is None:
                self.scripts[w] = self.script(w)
            with contextlib.suppress(StopIteration):  # a finished script holds still
                self.last[w] = next(self.scripts[w])
            actions[w] = self.last[w]
        return actions


def _action(positions, picks) -> np.ndarray:
    return np.concatenate([np.asarray(positions, dtype=np.float64), np.asarray(picks, dtype=np.float64)[:, None]],
                          axis=1)


class LowestPoint(_Scripted):
    """Unfold's baseline: pick up, then regrasp at the lowest point until two targets are held, then spread."""

    REGRASPS = 5
    LIFT_STEPS, SETTLE_STEPS, SPREAD = 4, 6, 0.95

    def script(self, w):
        hand = _Hands(self, w)
        yield from hand.pick_up()
        yield from hand.lowest_point_regrasps(self.REGRASPS)
        yield from hand.spread()


class KeyPointRegrasp(LowestPoint):
    """Unfold's garment-aware baseline: LowestPoint's regrasps, then the targets regrasped by their key points.

    After picking the garment up and ``LOWEST[garment]`` lowest-point regrasps (a towel: as
    LowestPoint; a shirt or pants: one, which lets the garment hang long so its parts separate),
    while the grasps are not two targets the free picker goes to the highest target not yet held
    (a shirt's shoulder, a waist corner of pants) where the key points observation puts it, closes
    there, checks what it took (a wrong particle is let go and the grasp tried again), lifts it
    beside the other grasp, which lets go; then the second target the same way, and the two are
    spread as LowestPoint does. Observations used: the key points (the garment's named points, what
    a key point detector on the camera image estimates), the lowest point (from the positions: the
    depth image seen from the side would give it) and which particle each picker holds (the
    gripper's own sensing).

    Swinging: a grasp let go drops the garment onto the other, and it swings as a pendulum 0.1-0.3 m
    a step (little damps it), too fast to catch. So a shirt's and pants' hand-overs are gentle
    (``GENTLE[garment]``): the old grasp is first carried under the new one, the cloth between them
    hanging straight, and let go there. The free picker aims where the key point will be a step
    later (its last step's displacement added), and key point regrasps go on, ``ATTEMPTS`` in all,
    while the episode has the steps left to hand over and spread. A grasp is kept within 1.5
    spacings (in the flat garment) of its target (half a spacing, the other layer's twin only, was
    tried: grasps on a swinging garment seldom land on the very particle, and it did worse). A
    towel's hand-overs stay abrupt: its five lowest-point regrasps need the steps.
    """

    LOWEST: ClassVar[dict] = {"towel": 5, "shirt": 1, "pants": 1}
    GENTLE: ClassVar[dict] = {"towel": False, "shirt": True, "pants": True}
    ATTEMPTS, WAIT_STEPS, PREDICT = 8, 8, True

    def script(self, w):
        hand = _Hands(self, w)
        yield from hand.pick_up()
        yield from hand.lowest_point_regrasps(self.LOWEST[self.env.task.garment])
        attempts = self.ATTEMPTS
        while not hand.holds_two_targets() and attempts > 0 and hand.has_time_to_regrasp():
            attempts = yield from hand.key_point_regrasp(attempts)
        yield from hand.spread()


class _Hands:
    """One world's two pickers as the regrasp scripts drive them: goals (2, 3) [m], picks (2,), who holds."""

    def __init__(self, policy, w):
        self.policy, self.w = policy, w
        self.env = env = policy.env
        task = env.task
        self.cloth = cloth = env.cloths[w]
        self.flat = cloth.positions.astype(np.float64)
        self.target_list = [int(t) for t in task.targets(cloth)]
        self.targets = set(self.target_list)
        self.top = task.hang_height(cloth)
        self.tolerance = 1.5 * spacing_of(cloth)
        self.side = 2.0 * env.pickers.reach  # the two grasps hang at x = -side and x = +side, y = 0
        self.goal = env.pickers.position[w].copy()
        self.picks = np.zeros(2)
        self.holder, self.free = 0, 1
        self.gentle = bool(getattr(policy, "GENTLE", {}).get(task.garment, False))

    def x(self) -> np.ndarray:
        return self.env.sim.positions(self.w).astype(np.float64)

    def action(self) -> np.ndarray:
        return _action(self.goal, self.picks)

    def near_target(self, particle) -> bool:
        return any(np.linalg.norm(self.flat[particle] - self.flat[t]) <= self.tolerance for t in self.targets)

    def holds_two_targets(self) -> bool:
        held = self.env.pickers.held[self.w]
        return bool((held >= 0).all() and self.near_target(held[0]) and self.near_target(held[1])
                    and np.linalg.norm(self.flat[held[0]] - self.flat[held[1]]) > 2 * self.tolerance)

    def pick_up(self):
        """Pick up the crumple at the particle nearest its middle seen from above (without self-collision its
        layers lie at one height, so "the highest point" says nothing), and hang it."""
        here = self.x()
        self.goal[0] = here[np.argmin(np.linalg.norm(here[:, :2] - here[:, :2].mean(axis=0), axis=1))]
        yield self.action()
        self.picks[0] = 1.0
        yield self.action()
        start = self.goal[0].copy()
        steps = self.policy.LIFT_STEPS
        for k in range(steps):
            self.goal[0] = start + (np.array([-self.side, 0.0, self.top]) - start) * (k + 1) / steps
            yield self.action()
        for _ in range(self.policy.SETTLE_STEPS):
            yield self.action()

    def hand_over(self):
        """Lift the free picker's new grasp beside the holder, let the holder go, settle; they swap roles.

        Gentle (the policy's ``GENTLE[garment]``): before letting go, the holder's grasp is carried under
        the new one, 0.9 x as far below it as the two points lie apart in the flat garment (the cloth
        between them hanging straight), so the garment does not drop onto the new grasp and swing."""
        start = self.goal[self.free].copy()
        beside = np.array([-np.sign(self.goal[self.holder, 0]) * self.side, 0.0, self.top])  # across from it
        steps = self.policy.LIFT_STEPS
        for k in range(steps):
            self.goal[self.free] = start + (beside - start) * (k + 1) / steps
            yield self.action()
        if self.gentle:
            held = self.env.pickers.held[self.w]
            apart = float(np.linalg.norm(self.flat[held[0]] - self.flat[held[1]])) if (held >= 0).all() else 0.0
            start = self.goal[self.holder].copy()
            under = beside - np.array([0.0, 0.0, min(0.9 * apart, self.top - 0.05)])
            for k in range(steps):
                self.goal[self.holder] = start + (under - start) * (k + 1) / steps
                yield self.action()
        self.picks[self.holder] = 0.0
        yield self.action()
        for _ in range(self.policy.SETTLE_STEPS):
            yield self.action()
        self.holder, self.free = self.free, self.holder

    def lowest_point_regrasps(self, regrasps: int):
        """Up to ``regrasps`` times: the free picker comes up from under the lowest point while picking (the first
        particle in reach is the lowest); stop once the two grasps are two targets, else hand over."""
        env, w, free = self.env, self.w, None
        for _ in range(regrasps):
            free = self.free
            for _attempt in range(3):  # come up from under the lowest point, picking: it is the first in reach
                below = self.x()[np.argmin(self.x()[:, 2])] - np.array([0.0, 0.0, 3.0 * env.pickers.reach])
                self.goal[free], self.picks[free] = below, 0.0
                yield self.action()
                self.goal[free], self.picks[free] = self.x()[np.argmin(self.x()[:, 2])], 1.0
                yield self.action()
                if env.pickers.held[w, free] >= 0:
                    break
            if env.pickers.held[w, free] < 0:  # the lowest point swung away each time: try again, never dropping it
                continue
            if self.holds_two_targets():
                break
            yield from self.hand_over()

    def steps_left(self) -> int:
        """Actions left in this world's episode."""
        return int(self.env.max_episode_steps - self.env.elapsed[self.w])

    def has_time_to_regrasp(self) -> bool:
        """Whether a key point grasp (open, close) and a hand-over still leave the steps to spread."""
        policy = self.policy
        return self.steps_left() >= 2 + (2 + self.gentle) * policy.LIFT_STEPS + 2 * policy.SETTLE_STEPS + 1

    def key_point_regrasp(self, attempts: int):
        """The free picker takes the highest target the holder does not hold, at its key point: it goes there open,
        closes, and keeps the grasp only if it took a particle within ``tolerance`` of that target (else lets go
        and tries again, while ``attempts`` last and the episode has the steps to hand over and spread); then
        hands over, unless the two grasps are already two targets. Returns the attempts left."""
        env, w, free = self.env, self.w, self.free
        policy = self.policy
        holding = env.pickers.held[w, self.holder]
        wanted = [t for t in self.target_list
                  if holding < 0 or np.linalg.norm(self.flat[t] - self.flat[holding]) > 2 * self.tolerance]
        if not wanted:
            return 0
        while attempts > 0 and self.has_time_to_regrasp():
            attempts -= 1
            target = max(wanted, key=lambda t: self.x()[t, 2])
            before = self.x()[target]
            for _ in range(policy.WAIT_STEPS):  # a swinging key point moves more than a reach a step: wait a bit
                before = self.x()[target]
                yield self.action()
                if np.linalg.norm(self.x()[target] - before) <= 0.5 * env.pickers.reach:
                    break
            for pick in (0.0, 1.0):  # open, to where the key point will be; close on it there
                here = self.x()[target]
                ahead = here + (here - before) if policy.PREDICT else here
                ahead[2] = max(ahead[2], 0.0)
                before = here
                self.goal[free], self.picks[free] = ahead, pick
                yield self.action()
            took = env.pickers.held[w, free]
            if took >= 0 and np.linalg.norm(self.flat[took] - self.flat[target]) <= self.tolerance:
                break
            self.picks[free] = 0.0
            if took >= 0:  # a wrong particle: let it go
                yield self.action()
        if env.pickers.held[w, free] < 0 or self.holds_two_targets():
            return attempts
        yield from self.hand_over()
        return attempts

    def spread(self):
        """Both grasps to the hang height, drawn apart along x to SPREAD x the flat distance of the targets nearest
        them (where the script believes it holds)."""
        env, w = self.env, self.w
        held = env.pickers.held[w]
        span = 0.0
        if (held >= 0).all():
            ends = [min(self.targets, key=lambda t, p=p: np.linalg.norm(self.flat[p] - self.flat[t])) for p in held]
            span = self.policy.SPREAD * float(np.linalg.norm(self.flat[ends[0]] - self.flat[ends[1]]))
        start = self.goal.copy()
        end = np.array([[-0.5 * span, 0.0, self.top], [0.5 * span, 0.0, self.top]])
        if self.goal[0, 0] > self.goal[1, 0]:  # keep each grasp on its side: no crossing over
            end = end[::-1].copy()
        steps = self.policy.LIFT_STEPS
        for k in range(steps):
            self.goal = start + (end - start) * (k + 1) / steps
            yield self.action()
        for _ in range(self.policy.SETTLE_STEPS):
            yield self.action()


class LiftAndLay(_Scripted):
    """Spread's baseline: lift the held points, draw them apart, sweep down and back to lay the garment out.

    ``SCHEDULE[garment]``: lift, hold (at most), sweep, release steps. Pants held by their legs hang from one point
    of each leg, so the body below the crotch turns about the vertical and swings, set going by the lift; swept
    down while turned it lands edge-on or half turned (round 6: 36 of 47 failures had the waist laid more than 30
    degrees off the legs). So pants are held at the top for one swing period (``period_steps``: a pendulum as long
    as the garment, 11 steps for the default 0.71 m pants), then until they are seen settled (``settled``):
    the waist corners (the free mirror pair of key points) within ``FACING`` degrees of the grasp line seen from
    above on this step and the last, and no key point moved more than ``SETTLED`` x the length in the last step,
    relative to the grasps; at most 16 steps. Each world decides on its own observations, in its own phase.
    Round 6 held pants a fixed 8 steps (``scripted.HeldCount``), tuned to the default pants: 6 steps gave 7 of 50.
    A towel or shirt hangs flat from two points of one panel and is swept at once (12 steps).
    """

    SPREAD = 0.95
    SCHEDULE: ClassVar[dict] = {"towel": (4, 0, 6, 2), "shirt": (4, 0, 6, 2), "pants": (4, 16, 6, 2)}
    SETTLED, FACING = 0.3, 30.0
    PAIRS = ((0, 2), (1, 3))  # the key points' mirror pairs (warp_cloth.envs.garments): left, right

    def __init__(self, env):
        super().__init__(env)
        self.previous = self.seen = None
        self.angle = self.previous_angle = np.full(env.num_envs, 180.0)
        self.holds = np.full(env.num_envs, -1)
        self.lengths = np.zeros(env.num_envs, dtype=np.int64)

    def __call__(self) -> np.ndarray:
        env = self.env
        x = env.sim.positions().astype(np.float64).reshape(env.num_envs, -1, 3)
        self.seen = x[:, env.observer.keypoint_indices] - env.pickers.position.mean(axis=1, keepdims=True)
        self.angle = np.array([self.facing(w) for w in range(env.num_envs)])
        for w in np.flatnonzero(env.elapsed == 0):
            self.holds[w], self.lengths[w] = -1, 0
        actions = super().__call__()
        self.previous, self.previous_angle = self.seen, self.angle
        return actions

    def _pairs(self, w) -> tuple:
        """(held pair, free pair) of key point indices, or (None, None) if the grasps are not a mirror pair."""
        held = {int(h) for h in self.env.episodes[w]["hold"]}
        indices = [int(i) for i in self.env.observer.keypoint_indices]
        for pair, other in (self.PAIRS, self.PAIRS[::-1]):
            if len(indices) > max(pair + other) and {indices[pair[0]], indices[pair[1]]} == held:
                return pair, other
        return None, None

    def facing(self, w) -> float:
        """The angle [degrees] seen from above between world ``w``'s free mirror pair (left to right: a towel's top
        corners, a shirt's shoulders, the waist corners of pants) and its held pair: 0 when the hanging garment
        faces the sweep, 180 when it has turned about the vertical half round; 0 when the grasps are no pair."""
        held, free = self._pairs(w)
        if held is None:
            return 0.0
        a = self.seen[w, held[1], :2] - self.seen[w, held[0], :2]
        b = self.seen[w, free[1], :2] - self.seen[w, free[0], :2]
        cosine = a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12)
        return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))

    def swing(self, w) -> float:
        """How far [m] world ``w``'s key points moved over the last step, relative to the grasps' middle."""
        return float(np.linalg.norm(self.seen[w] - self.previous[w], axis=1).max())

    @staticmethod
    def period_steps(length) -> int:
        """Steps (actions of PICKER_FRAMES frames) in one period of a pendulum as long as the garment, ``length`` [m]:
        2 pi sqrt(length / g) (11 steps for the default 0.71 m pants; half the length, 8 steps, was tried: 89 of 100
        light pants against 95)."""
        return math.ceil(2.0 * math.pi * math.sqrt(length / GRAVITY) / (PICKER_FRAMES * FRAME_TIME))

    def settled(self, w, length) -> bool:
        """Whether world ``w``'s hanging garment faces the sweep (``FACING``, this step and the last) and swings less
        than ``SETTLED`` x its ``length`` [m] a step."""
        return bool(self.swing(w) <= self.SETTLED * length and self.angle[w] <= self.FACING
                    and self.previous_angle[w] <= self.FACING)

    def script(self, w):
        env, task = self.env, self.env.task
        cloth = env.cloths[w]
        flat = cloth.positions.astype(np.float64)
        held = env.episodes[w]["hold"]
        span = self.SPREAD * float(np.linalg.norm(flat[held[1]] - flat[held[0]]))
        extent = np.ptp(flat[:, :2], axis=0)
        direction = (flat[held[1], :2] - flat[held[0], :2])
        direction /= np.linalg.norm(direction)
        length = float(abs(extent @ np.array([-direction[1], direction[0]])))  # across the grasp line
        floor = cloth.material.thickness + 0.005 * task.scale
        picks = np.ones(2)
        start = env.pickers.position[w].copy()
        high = np.array([[-0.5 * span, 0.5 * length, 1.1 * length + floor], [0.5 * span, 0.5 * length,
                                                                                1.1 * length + floor]])
        lift, hold, sweep, release = self.SCHEDULE[task.garment]
        for k in range(lift):
            yield _action(start + (high - start) * (k + 1) / lift, picks)
        least = self.period_steps(length) if hold else 0
        for k in range(hold):  # a swing period, then until it faces the sweep and swings little (at most ``hold``)
            if k >= least and self.settled(w, length):
                break
            yield _action(high, picks)
        self.holds[w] = env.elapsed[w] - lift
        self.lengths[w] = env.elapsed[w] + sweep + release
        low = high.copy()
        low[:, 1], low[:, 2] = -0.5 * length, floor
        for k in range(sweep):
            yield _action(high + (low - high) * (k + 1) / sweep, picks)
        for _ in range(release):
            yield _action(low, np.zeros(2))

