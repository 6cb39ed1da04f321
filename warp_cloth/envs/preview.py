"""Pictures of an environment's episode: record one world's cloth, pickers and floor per step for the preview writer.

    import warp_cloth as wc
    recording = wc.envs.record("Unfold", seed=0, width=0.2, height=0.2, spacing=0.04)
    recording.preview("unfold.gif")              # or wc.vision.write_preview(recording.frames, ...)

The frames are a ``warp_cloth.vision.shading.SceneFrames`` drawn by ``write_preview`` (the same
renderer and default camera as ``RunResult.preview``); the pickers are drawn as small spheres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import check_int
from ..errors import ConfigurationError

__all__ = ["Recording", "record"]


@dataclass
class Recording:
    """One recorded episode of world 0.

    ``frames``: its SceneFrames (frame 0 the reset state, then one per step; ``fps`` makes the animation
    real time); ``steps``: the actions taken; ``success`` and ``normalized_performance``: the last step's.
    """

    frames: object
    steps: int
    success: bool
    normalized_performance: float

    def preview(self, path, **options):
        """Write the episode to ``path`` (.gif, .mp4 or a .png contact sheet); the options are
        ``warp_cloth.vision.write_preview``'s (``width``, ``height``, ``frames``, ``camera``, ...). Returns the path."""
        from ..vision.preview import write_preview

        return write_preview(self.frames, path, **options)


def _pose(point) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = point
    return pose


def record(name: str, *, steps: int | None = None, seed: int = 0, device=None, policy=None,
           **task_options) -> Recording:
    """Run one seeded episode of task ``name`` in one world and keep what a preview draws.

    ``policy``: None for the task's scripted policy (``scripted.POLICIES``), or a callable
    ``policy(env) -> actions`` (shape ``env.action_space.shape``; then ``action=`` picks the action mode,
    default "picker"). ``steps``: at most this many actions (default ``scripted.steps_of(name, garment)``); the
    episode stops early when it terminates. ``seed``: the reset's seed (the same episode as world 0 of
    ``evaluate(name, seed=seed)``). Other keywords go to ``wc.envs.make``. Returns a ``Recording`` whose
    ``frames`` hold the towel's (n, 3) positions [m] after the reset and after each step, each picker as a
    sphere of half its reach, and the floor.
    """
    from ..colliders import Sphere
    from ..vision.shading import SceneFrames
    from . import make
    from .scripted import POLICIES, steps_of

    if name not in POLICIES:
        raise ConfigurationError(f"name must be one of {list(POLICIES)}, got {name!r}")
    steps = check_int("steps", steps_of(name, task_options.get("garment", "towel")) if steps is None else steps, low=1)
    if policy is None:
        action = POLICIES[name].action
        if task_options.pop("action", action) != action:
            raise ConfigurationError(f"{name}'s scripted policy acts with action={action!r}; give policy= for another")
    else:
        if not callable(policy):
            raise ConfigurationError(f"policy must be a callable policy(env) -> actions, got {policy!r}")
        action = task_options.pop("action", "picker")
    env = make(name, 1, device=device, action=action, max_episode_steps=steps, **task_options)
    try:
        env.reset(seed=seed)
        act = POLICIES[name](env) if policy is None else (lambda: policy(env))
        scene = env.sim.scenes[0]
        positions, pickers, times = [env.sim.positions(0).copy()], [env.pickers.position[0].copy()], [env.sim.time]
        infos, taken = None, 0
        for _ in range(steps):
            _, _, terminated, truncated, infos = env.step(act())
            taken += 1
            positions.append(env.sim.positions(0).copy())
            pickers.append(env.pickers.position[0].copy())
            times.append(env.sim.time)
            if terminated[0] or truncated[0]:
                break
        radius = 0.5 * env.pickers.reach
        spheres = [(Sphere((0.0, 0.0, 0.0), radius, name=f"picker_{k}"), [_pose(p[k]) for p in pickers])
                   for k in range(env.pickers.count)]
        colliders = [(c, [c.pose_at(t) for t in times]) for c in scene.colliders]
        fps = taken / max(times[-1] - times[0], 1e-9)
        frames = SceneFrames(faces=scene.cloth.faces, positions=positions, colliders=colliders + spheres,
                             ground=scene.ground_height if scene.ground else None, fps=fps,
                             cloth_name=scene.cloth.name)
        return Recording(frames, taken, bool(infos["success"][0]), float(infos["normalized_performance"][0]))
    finally:
        env.close()
