"""Scripted baselines: one hand-written policy per task, and their success rates over seeded episodes.

The policies read the towel's named corners from the environment (ground truth, as a scripted
baseline may) and act through the environment's own action space:

- ClothFlatten, ``CornerPulls`` (pick_place): each step the two exposed corners (a shirt's or pants' key
  points) farthest from where a flat towel (garment) centred in the workspace would put them are
  picked and placed there, until the cloth covers 95 % of its flat area.
- ClothFold, ``ArcFold`` (picker, the default): the two left key points are picked and each carried along
  the half circle about the fold line (centre midway to its mirror key point) onto the right ones,
  held, let go. ``HalfFold`` (pick_place, one step): the left corners carried onto the right ones in
  one pick-and-place (aimed a tenth of the width short); it leaves the crease standing.
- ClothDrop, ``LayDown`` (picker): the held edge swings forward until the towel's lower edge
  touches the floor at the target's far end, then is drawn back to x = 0 at the floor, then let go.
- Hang, ``Lift`` (picker): the held corner goes straight up to 1.3 x the towel's diagonal and stays.
- Unfold, ``KeyPointRegrasp`` (picker, warp_cloth.envs.regrasp): lowest-point regrasps, then a shirt's
  shoulders or the waist corners of pants regrasped at their key points; ``LowestPoint`` alone is
  the towel's classic baseline.
- Spread, ``LiftAndLay`` (picker, warp_cloth.envs.regrasp): pants held at the top until seen settled;
  ``HeldCount`` is round 6's fixed count, kept to compare with.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .._validate import check_int
from ..errors import ConfigurationError
from ..tasks import coverage
from .actions import _highest_under
from .regrasp import KeyPointRegrasp, LiftAndLay, LowestPoint, _action, _Scripted

__all__ = ["GARMENT_STEPS", "POLICIES", "STEPS", "ArcFold", "CornerPulls", "HalfFold", "HeldCount", "KeyPointRegrasp",
           "LayDown",
           "Lift", "LiftAndLay", "LowestPoint", "evaluate", "steps_of"]


def _corners(env) -> np.ndarray:
    """Every world's corners (W, 4, 3) [m]: bottom_left, top_left, bottom_right, top_right."""
    x = env.sim.positions().astype(np.float64).reshape(env.num_envs, -1, 3)
    return x[:, env.observer.keypoint_indices]


class _Stateless:
    """A policy that decides each step from the environment alone: it keeps only the environment."""

    def __init__(self, env):
        self.env = env


class CornerPulls(_Stateless):
    """ClothFlatten's baseline (action "pick_place"): pull the two worst exposed key points to where the flat
    garment centred in the workspace has them, until the cloth covers ``DONE`` of its flat area.

    Targets are centred on the origin, where the start was centred (SoftGym's ``center_object``), not on
    the cloth's current middle: pulls aimed at a drifting middle walked the cloth out of the pickers'
    box. Once the covered area (what the top camera's silhouette shows; here ``wc.tasks.coverage`` of
    the positions) reaches ``DONE`` x flat, it picks nothing (a pick where there is no cloth is idle).
    Reads the key points and the particle positions (the exposure test, the coverage).

    Pants (``OWN_PLACE[garment]``): a pick takes the highest particle within reach of its point, seldom the
    key point itself on a two-layer garment lying at one height (it or its back-layer twin in 13 of 434
    pulls in 30 seeded episodes; 19 % of all took a particle more than two spacings off, another part of
    the pants lying there), and the old rule put that particle where the key point belongs and kept
    pulling the exposed key points already within two spacings of their places (84 of the 434) while a
    twisted waist corner under the other layer was never pulled.
    So for pants each key point's pick is predicted (the action's own rule), the particle it takes goes to
    its own place in the flat garment, and the two whose taken particles lie farthest from their places
    are pulled, covered or not (a covered corner's pick lifts what lies over it to where that belongs).
    Towels and shirts keep the exposed-first rule.
    """

    action = "pick_place"
    DONE = 0.95
    OWN_PLACE: ClassVar[dict] = {"towel": False, "shirt": False, "pants": True}

    def __call__(self) -> np.ndarray:
        env = self.env
        corners = _corners(env)
        actions = np.zeros(env.action_space.shape)
        nowhere = np.tile(env.workspace[0][:2], 2)  # a corner of the pickers' box, clear of the cloth
        for w, cloth in enumerate(env.cloths):
            x = env.sim.positions(w).astype(np.float64)
            episode = env.episodes[w]
            if coverage(cloth, x) / episode["faces_area"] >= self.DONE:
                actions[w] = nowhere
                continue
            if self.OWN_PLACE[env.task.garment]:
                actions[w] = self._own_places(cloth, x, corners[w])
                continue
            lattice = cloth.lattice
            if lattice is not None:
                half = 0.5 * np.array([(lattice.nx - 1) * lattice.spacing_i, (lattice.ny - 1) * lattice.spacing_j])
                signs = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]])
                targets = signs * half
            else:  # a shirt or pants: each key point where the flat garment centred on the origin has it
                flat = cloth.positions.astype(np.float64)[:, :2]
                targets = flat[env.observer.keypoint_indices] - flat.mean(axis=0)
            error = np.linalg.norm(corners[w, :, :2] - targets, axis=1)
            # A corner under another layer cannot be picked from above: pull exposed corners first.
            near = np.linalg.norm(x[None, :, :2] - corners[w, :, None, :2], axis=2) <= env.pickers.reach
            exposed = corners[w, :, 2] >= np.where(near, x[None, :, 2], -np.inf).max(axis=1) - 1e-4
            order = np.lexsort((-error, ~exposed))
            worst = order[: env.task.pickers]
            for k, corner in enumerate(worst):
                actions[w, k] = [*corners[w, corner, :2], *targets[corner]]
        return actions

    def _own_places(self, cloth, x, corners) -> np.ndarray:
        """One world's picks (P, 4): at the key points whose picks take the particles farthest from their own
        places (the flat garment centred on the origin), each carried to its place. x (n, 3), corners (K, 3) [m]."""
        env = self.env
        flat = cloth.positions.astype(np.float64)[:, :2]
        places = flat - flat.mean(axis=0)
        reach = env.pickers.reach
        taken = np.zeros((1, len(x)), dtype=bool)
        picks = [int(_highest_under(x[None], corner[None, :2], reach, taken)[0]) for corner in corners]
        error = [np.linalg.norm(x[p, :2] - places[p]) if p >= 0 else -np.inf for p in picks]
        actions = np.tile(env.workspace[0][:2], (env.task.pickers, 2))  # idle: nothing under a box corner
        k = 0
        for corner in sorted(range(len(corners)), key=lambda c: -error[c]):
            if k == env.task.pickers:
                break
            particle = int(_highest_under(x[None], corners[None, corner, :2], reach, taken)[0])
            if particle < 0:
                continue
            taken[0, particle] = True  # the next picker cannot take it (the action's rule)
            actions[k] = [*corners[corner, :2], *places[particle]]
            k += 1
        return actions


class HalfFold(_Stateless):
    """ClothFold's baseline (action "pick_place"): bottom_left onto bottom_right, top_left onto top_right."""

    action = "pick_place"
    INSET = 0.1

    def __call__(self) -> np.ndarray:
        corners = _corners(self.env)
        actions = np.zeros(self.env.action_space.shape)
        for k, (moved, onto) in enumerate(((0, 2), (1, 3))):
            # Aim INSET of the way short of the far corner: the crease's bend carries the layer on.
            target = corners[:, onto, :2] + self.INSET * (corners[:, moved, :2] - corners[:, onto, :2])
            actions[:, k] = np.concatenate([corners[:, moved, :2], target], axis=1)
        return actions


class ArcFold(_Scripted):
    """ClothFold's baseline (action "picker"): lay the left half over the right along the fold's own arc.

    SoftGym's fold heuristic (``run_heuristic`` of its cloth fold heuristic, run by its
    experiments/run_heuristic.py) moves the pickers to the two corners of the near edge, picks, lifts, carries
    them at a fixed height to the far edge and lets go. Here each picked key point (0: bottom_left, 1:
    top_left, or the garment's left hem and shoulder / leg and waist) follows the half circle in the
    vertical plane through it and its mirror key point (2, 3), centred midway between them: the path of
    that point when the cloth turns about the fold line, so the near half is neither dragged nor
    stretched while the far half is laid over it. The circle's height over its radius is ``LIFT``
    (per garment: a two-layer shirt needs its crease carried a little higher, pants lower). Steps:
    open over the points, close, ``ARC_STEPS`` along the arc, ``HOLD_STEPS`` still, let go and settle
    ``SETTLE_STEPS``. Reads the key points only (as SoftGym's heuristic reads the corners).
    """

    ARC_STEPS, HOLD_STEPS, SETTLE_STEPS = 10, 2, 3
    LIFT: ClassVar[dict] = {"towel": 0.5, "shirt": 0.55, "pants": 0.45}
    PAIRS = ((0, 2), (1, 3))

    def script(self, w):
        env = self.env
        keypoints = env.observer.keypoint_indices
        x = env.sim.positions(w).astype(np.float64)
        moved = np.array([x[keypoints[a]] for a, _ in self.PAIRS])
        onto = np.array([x[keypoints[b]] for _, b in self.PAIRS])
        picks = np.zeros(2)
        yield _action(moved, picks)  # open, over the points
        picks[:] = 1.0
        yield _action(moved, picks)  # close
        radius = 0.5 * np.linalg.norm(onto[:, :2] - moved[:, :2], axis=1)[:, None]
        lift = self.LIFT[env.task.garment]
        goal = moved
        for k in range(self.ARC_STEPS):
            angle = np.pi * (k + 1) / self.ARC_STEPS
            goal = moved + (onto - moved) * 0.5 * (1.0 - np.cos(angle))
            goal[:, 2:] += 2.0 * lift * radius * np.sin(angle)
            yield _action(goal, picks)
        for _ in range(self.HOLD_STEPS):
            yield _action(goal, picks)
        picks[:] = 0.0
        for _ in range(self.SETTLE_STEPS):
            yield _action(goal, picks)


class LayDown(_Stateless):
    """ClothDrop's baseline (action "picker"): swing forward over 3 steps, draw back over 4, let go."""

    action = "picker"
    FORWARD, BACK = 3, 4

    def __call__(self) -> np.ndarray:
        env = self.env
        actions = np.zeros(env.action_space.shape)
        for w, cloth in enumerate(env.cloths):
            lattice = cloth.lattice
            length = (lattice.nx - 1) * lattice.spacing_i
            step = int(env.elapsed[w])
            start = env.episodes[w]["pickers"]
            floor = 0.5 * cloth.material.thickness + 0.005 * env.task.scale
            forward = start.copy()
            forward[:, 0], forward[:, 2] = length, length + floor
            back = forward.copy()
            back[:, 0], back[:, 2] = 0.0, floor
            if step < self.FORWARD:
                target, pick = start + (forward - start) * (step + 1) / self.FORWARD, 1.0
            elif step < self.FORWARD + self.BACK:
                target, pick = forward + (back - forward) * (step + 1 - self.FORWARD) / self.BACK, 1.0
            else:
                target, pick = back, 0.0
            actions[w, :, :3] = target
            actions[w, :, 3] = pick
        return actions


class Lift(_Stateless):
    """Hang's baseline (action "picker"): lift the held corner straight up to 1.3 x the towel's diagonal over 4
    steps, then hold it there."""

    action = "picker"
    STEPS = 4

    def __call__(self) -> np.ndarray:
        env = self.env
        actions = np.zeros(env.action_space.shape)
        for w, cloth in enumerate(env.cloths):
            start = env.episodes[w]["pickers"]
            extent = np.ptp(cloth.positions[:, :2], axis=0)
            top = start.copy()
            top[:, 2] = 1.3 * float(np.hypot(*extent))
            fraction = min(int(env.elapsed[w]) + 1, self.STEPS) / self.STEPS
            actions[w, :, :3] = start + (top - start) * fraction
            actions[w, :, 3] = 1.0
        return actions


class HeldCount(LiftAndLay):
    """Spread's LiftAndLay as round 6 had it, to compare with: pants held at the top a fixed 8 steps (20 in all), a
    towel or shirt swept at once; nothing observed."""

    SCHEDULE: ClassVar[dict] = {"towel": (4, 0, 6, 2), "shirt": (4, 0, 6, 2), "pants": (4, 8, 6, 2)}

    def settled(self, w, length) -> bool:
        return False


POLICIES = {"ClothFlatten": CornerPulls, "ClothFold": ArcFold, "ClothDrop": LayDown, "Hang": Lift,
            "Unfold": KeyPointRegrasp, "Spread": LiftAndLay}
"""The scripted policy of each task."""
STEPS = {"ClothFlatten": 10, "ClothFold": 17, "ClothDrop": 9, "Hang": 6, "Unfold": 100, "Spread": 12}
"""How many actions ``evaluate`` gives each task's policy by default (``steps_of``: a garment's own)."""
GARMENT_STEPS = {("Spread", garment): sum(schedule) for garment, schedule in LiftAndLay.SCHEDULE.items()}
"""(task, garment) pairs whose policy's length depends on the garment: LiftAndLay's schedule (it holds pants at the
top until they hang still, at most 16 steps: 28 in all, at most; 12 for a towel or shirt)."""


def steps_of(name: str, garment: str = "towel") -> int:
    """How many actions task ``name``'s scripted policy takes on ``garment`` (``STEPS`` unless ``GARMENT_STEPS``).

    ``name``: a task's name (a key of ``STEPS``, e.g. "Spread"), not an environment; ``garment``: its garment."""
    if not isinstance(name, str) or name not in STEPS:
        raise ConfigurationError(f"name must be a task's name, one of {list(STEPS)}, got {name!r}")
    return GARMENT_STEPS.get((name, garment), STEPS[name])


def evaluate(name: str, episodes: int = 8, *, num_envs: int = 4, steps: int | None = None, seed: int = 0,
             device=None, policy=None, **task_options) -> dict:
    """Run ``name``'s scripted policy (or ``policy``, a class of this module's kind) for ``episodes`` seeded episodes
    (batches of ``num_envs`` worlds, batch b reset with seed ``seed + b``), ``steps`` actions at most each (default:
    the policy's own longest, ``steps_of``).

    A policy that says how long each world's episode is (``lengths``, LiftAndLay's: its hold ends when the garment
    hangs still) is judged at each world's own last action, and a batch stops once every world is done; others are
    judged at the last step. Returns ``{"episodes", "successes", "success_rate", "normalized_performance", "steps"}``
    (the mean of the judged steps' normalized performance; ``steps``, every episode's length).
    """
    from . import make

    episodes = check_int("episodes", episodes, low=1)
    num_envs = check_int("num_envs", num_envs, low=1)
    policy_class = POLICIES[name] if policy is None else policy
    if not callable(policy_class) or not hasattr(policy_class, "action"):
        raise ConfigurationError(f"policy must be a scripted policy class (with an action mode), got {policy!r}")
    steps = steps or steps_of(name, task_options.get("garment", "towel"))
    steps = check_int("steps", steps, low=1)
    env = make(name, num_envs, device=device, action=policy_class.action, max_episode_steps=steps, **task_options)
    agent = policy_class(env)
    successes, performance, lengths, done = 0, [], [], 0
    batch = 0
    while done < episodes:
        env.reset(seed=seed + batch)
        judged = {"success": [], "normalized_performance": []}
        for step in range(steps):
            _, _, _, _, infos = env.step(agent())
            for key, values in judged.items():
                values.append(infos[key].copy())
            own = getattr(agent, "lengths", None)
            if own is not None and (own > 0).all() and step + 1 >= own.max():
                break
        own = getattr(agent, "lengths", None)
        last = len(judged["success"])
        ends = np.full(num_envs, last) if own is None else np.where(own > 0, np.minimum(own, last), last)
        take = min(num_envs, episodes - done)
        worlds = np.arange(take)
        successes += int(np.count_nonzero(np.array(judged["success"])[ends[:take] - 1, worlds]))
        performance.extend(np.array(judged["normalized_performance"])[ends[:take] - 1, worlds].tolist())
        lengths.extend(ends[:take].tolist())
        done += take
        batch += 1
    env.close()
    return {"episodes": episodes, "successes": successes, "success_rate": successes / episodes,
            "normalized_performance": float(np.mean(performance)), "steps": lengths}
