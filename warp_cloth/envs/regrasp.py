"""Scripted baselines of Unfold and Spread: the lowest-point regrasp, and lift-and-lay.

``LowestPoint`` (Unfold, picker actions), per world: picker 0 takes the crumple at the particle nearest its
middle seen from above and lifts it to ``task.hang_height``; then, up to ``REGRASPS`` times,
the free picker goes under the lowest particle and comes up to it picking (the first particle in
reach is the lowest), and
if the two held particles are not yet two of the task's targets it lifts its grasp beside the other
picker, which lets go; the garment now hangs from the new grasp. Once both hold targets, the new
grasp is lifted to the hang height and the two are drawn apart to ``SPREAD`` x their flat distance.
The script reads particle positions and which particles the pickers hold (ground truth, as a
scripted baseline may); the targets test stands in for a corner detector.

``LiftAndLay`` (Spread, picker actions): the held points are lifted to 1.1 x the garment's length
and drawn apart to ``SPREAD`` x their flat distance, then swept down and back so the hanging garment
is laid along the floor (as ClothDrop's LayDown), then let go.
"""

from __future__ import annotations

import contextlib

import numpy as np

from .garments import spacing_of

__all__ = ["LiftAndLay", "LowestPoint"]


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
        env, task = self.env, self.env.task
        cloth = env.cloths[w]
        flat = cloth.positions.astype(np.float64)
        targets = set(task.targets(cloth).tolist())
        top = task.hang_height(cloth)
        tolerance = 1.5 * spacing_of(cloth)

        def x():
            return env.sim.positions(w).astype(np.float64)

        def near_target(particle):
            return any(np.linalg.norm(flat[particle] - flat[t]) <= tolerance for t in targets)

        goal = env.pickers.position[w].copy()
        picks = np.zeros(2)
        # Pick up the crumple at the particle nearest its middle seen from above (without self-collision its
        # layers lie at one height, so "the highest point" says nothing), and hang it.
        here = x()
        goal[0] = here[np.argmin(np.linalg.norm(here[:, :2] - here[:, :2].mean(axis=0), axis=1))]
        yield _action(goal, picks)
        picks[0] = 1.0
        yield _action(goal, picks)
        start = goal[0].copy()
        side = 2.0 * env.pickers.reach  # the two grasps hang at x = -side and x = +side, y = 0
        for k in range(self.LIFT_STEPS):
            goal[0] = start + (np.array([-side, 0.0, top]) - start) * (k + 1) / self.LIFT_STEPS
            yield _action(goal, picks)
        for _ in range(self.SETTLE_STEPS):
            yield _action(goal, picks)
        holder, free = 0, 1
        for _ in range(self.REGRASPS):
            for _attempt in range(3):  # come up from under the lowest point, picking: it is the first in reach
                below = x()[np.argmin(x()[:, 2])] - np.array([0.0, 0.0, 3.0 * env.pickers.reach])
                goal[free], picks[free] = below, 0.0
                yield _action(goal, picks)
                goal[free], picks[free] = x()[np.argmin(x()[:, 2])], 1.0
                yield _action(goal, picks)
                if env.pickers.held[w, free] >= 0:
                    break
            held = env.pickers.held[w]
            if held[free] < 0:  # the lowest point swung away each time: try again, never dropping the garment
                continue
            if near_target(held[free]) and near_target(held[holder]) \
                    and np.linalg.norm(flat[held[free]] - flat[held[holder]]) > 2 * tolerance:
                break
            # Not yet: lift the new grasp beside the holder, and let the holder go.
            start = goal[free].copy()
            beside = np.array([-np.sign(goal[holder, 0]) * side, 0.0, top])  # across from the holder
            for k in range(self.LIFT_STEPS):
                goal[free] = start + (beside - start) * (k + 1) / self.LIFT_STEPS
                yield _action(goal, picks)
            picks[holder] = 0.0
            yield _action(goal, picks)
            for _ in range(self.SETTLE_STEPS):
                yield _action(goal, picks)
            holder, free = free, holder
        # Spread: both grasps to the hang height, drawn apart along x to SPREAD x their flat distance.
        held = env.pickers.held[w]
        span = 0.0
        if (held >= 0).all():  # the flat distance of the targets nearest the grasps (where it believes it holds)
            ends = [min(targets, key=lambda t, p=p: np.linalg.norm(flat[p] - flat[t])) for p in held]
            span = self.SPREAD * float(np.linalg.norm(flat[ends[0]] - flat[ends[1]]))
        start = goal.copy()
        end = np.array([[-0.5 * span, 0.0, top], [0.5 * span, 0.0, top]])
        if goal[0, 0] > goal[1, 0]:  # keep each grasp on its side: no crossing over
            end = end[::-1].copy()
        for k in range(self.LIFT_STEPS):
            goal = start + (end - start) * (k + 1) / self.LIFT_STEPS
            yield _action(goal, picks)
        for _ in range(self.SETTLE_STEPS):
            yield _action(goal, picks)


class LiftAndLay(_Scripted):
    """Spread's baseline: lift the held points, draw them apart, sweep down and back to lay the garment out."""

    LIFT_STEPS, SWEEP_STEPS, SPREAD = 4, 6, 0.95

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
        for k in range(self.LIFT_STEPS):
            yield _action(start + (high - start) * (k + 1) / self.LIFT_STEPS, picks)
        low = high.copy()
        low[:, 1], low[:, 2] = -0.5 * length, floor
        for k in range(self.SWEEP_STEPS):
            yield _action(high + (low - high) * (k + 1) / self.SWEEP_STEPS, picks)
        yield _action(low, np.zeros(2))
        yield _action(low, np.zeros(2))
