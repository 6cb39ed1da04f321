"""``ClothVectorEnv``: a Gymnasium 1.x VectorEnv whose environments are the worlds of one batched Simulator.

Every ``step`` advances all worlds with the same launches; each world has its own towel, pickers,
random stream and episode. Autoreset is Gymnasium's NEXT_STEP mode (``metadata["autoreset_mode"]``):
the step after a world's episode ended resets that world, ignores its action and returns its first
observation with reward 0. A seeded ``reset`` draws every world's towel (size, stiffness) and starts
from ``SeedSequence(seed).spawn(num_envs)`` (or one seed per world), so the same seed gives the same
episodes, bitwise on the CPU; world k's stream does not depend on num_envs.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .._validate import check_choice, check_int
from ..errors import ConfigurationError
from ..simulator import Simulator
from .actions import ACTIONS, act
from .garments import spacing_of
from .observations import OBSERVATIONS, Observer
from .picker import Pickers
from .scoring import WorldScores

__all__ = ["FRAME_TIME", "SIM_DEFAULTS", "ClothVectorEnv"]

FRAME_TIME = 1.0 / 60.0  # [s] one picker move; the Simulator runs round(FRAME_TIME / dt) substeps per frame
SIM_DEFAULTS = {"integrator": "xpbd", "dt": 1.0 / 240.0, "on_divergence": "freeze"}
"""The Simulator keywords an environment uses unless ``sim_options`` overrides them."""


class ClothVectorEnv(VectorEnv):
    """``num_envs`` worlds of ``task`` (a warp_cloth.envs.tasks.Task) on ``device``. Build with ``wc.envs.make``.

    observation: a name of OBSERVATIONS or a list of them (then a Dict space); action: "picker",
    "pick_place" or "gripper" (warp_cloth.envs.actions; the gripper's ``arm``, ``arm_bases`` and
    ``max_displacement``: warp_cloth.envs.gripper_action); ``points``, ``points_frame``, ``depth_noise``:
    the "points" observation (warp_cloth.envs.observations); sim_options: Simulator keywords over SIM_DEFAULTS;
    camera_noise: (position [m], angle [rad]) standard deviations of each world's camera pose, drawn
    per episode from the world's stream (depth, silhouette and render() see it).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array", "depth_array"], "autoreset_mode": AutoresetMode.NEXT_STEP,
                "render_fps": 30}

    def __init__(self, task, num_envs: int, *, device=None, observation="keypoints", action="picker", seed=None,
                 render_mode: str | None = None, sim_options: dict | None = None, image_size: int = 64,
                 render_size: int = 128, camera_noise=(0.0, 0.0), arm=None, arm_bases=None, max_displacement=None,
                 points: int = 1024, points_frame: str = "world", depth_noise: float = 0.0):
        self.task = task
        self.num_envs = check_int("num_envs", num_envs, low=1)
        self.device = device
        self.action_mode = check_choice("action", action, list(ACTIONS))
        if self.action_mode == "pick_place" and not task.supports_pick_place:
            raise ConfigurationError(f'{task.name} does not take action="pick_place" (one pick and place per step, '
                                     'for ClothFlatten and ClothFold): use action="picker" (move, close and open '
                                     'the pickers) or "gripper" (the arms)')
        names = [observation] if isinstance(observation, str) else list(observation)
        if not names:
            raise ConfigurationError(f"observation must be one of {list(OBSERVATIONS)} or a list of them")
        for name in names:
            check_choice("observation", name, list(OBSERVATIONS))
        self.observation_names = names
        self.render_mode = None if render_mode is None else check_choice("render_mode", render_mode,
                                                                         self.metadata["render_modes"])
        if sim_options is not None and not isinstance(sim_options, dict):
            raise ConfigurationError(f"sim_options must be a dict of Simulator keywords, got {sim_options!r}")
        self.sim_options = {**SIM_DEFAULTS, **(sim_options or {})}
        self.image_size = check_int("image_size", image_size, low=1)
        self.render_size = check_int("render_size", render_size, low=1)
        self.camera_noise = _camera_noise(camera_noise)
        self.arms = _arms(task, self.action_mode, self.num_envs, device, arm, arm_bases, max_displacement)
        self.default_seed = seed
        self.max_episode_steps = task.max_episode_steps or (10 if self.action_mode == "pick_place" else 100)
        # Spaces need the particle count: build one towel of the task's size.
        probe = task.world_cloth(np.random.default_rng(0))
        self.observer = Observer(task, names, probe, task.pickers, self.image_size, points=points,
                                 points_frame=points_frame, depth_noise=depth_noise)
        self.single_observation_space = self.observer.space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        low, high = task.workspace()
        self.workspace = (low, high)
        pickers = task.pickers
        if self.action_mode == "picker":  # SoftGym's PickerPickPlace: [x, y, z, pick] per picker
            a_low, a_high = np.tile([*low, 0.0], (pickers, 1)), np.tile([*high, 1.0], (pickers, 1))
        elif self.action_mode == "gripper":  # [dx, dy, dz, grip] per arm (warp_cloth.envs.gripper_action)
            a_low, a_high = self.arms.bounds()
        else:  # pick at (x, y), place at (x, y), per picker
            a_low, a_high = np.tile([*low[:2], *low[:2]], (pickers, 1)), np.tile([*high[:2], *high[:2]], (pickers, 1))
        self.single_action_space = spaces.Box(a_low.astype(np.float32), a_high.astype(np.float32), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.sim = None
        self.pickers = None
        self.scorer = None
        self.closed = False
        self._key = None

    # --- building ---------------------------------------------------------------------------------
    def _make_simulator(self, scenes) -> Simulator:
        return Simulator(scenes, device=self.device, **self.sim_options)

    def _seed_streams(self, seed) -> list:
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ConfigurationError(f"seed must be one int or {self.num_envs} of them, got {len(seed)}")
            sequences = [np.random.SeedSequence(check_int("seed", int(s) if isinstance(s, np.integer) else s, low=0))
                         for s in seed]
        else:
            seed = None if seed is None else check_int("seed", int(seed) if isinstance(seed, np.integer) else seed,
                                                       low=0)
            sequences = np.random.SeedSequence(seed).spawn(self.num_envs)
        return [np.random.default_rng(s) for s in sequences]

    def _build(self, seed) -> None:
        """Draw every world's towel, build (or keep) the Simulator, let the task prepare its starts."""
        self.rngs = self._seed_streams(seed)
        self.cloths = [self.task.world_cloth(rng) for rng in self.rngs]
        key = tuple((c.material, c.lattice, c.particle_count, c._rest_positions.tobytes()) for c in self.cloths)
        if self.sim is None or key != self._key:
            self.sim = self._make_simulator([self.task.scene(c) for c in self.cloths])
            frame_substeps = max(1, round(FRAME_TIME / self.sim.dt))
            reach = 2.0 * max(c.lattice.spacing_i if c.lattice is not None else spacing_of(c) for c in self.cloths)
            self.pickers = Pickers(self.sim, self.task.pickers, reach, frame_substeps)
            self._key = key
        self.task.prepare(self.cloths, self.rngs, self._make_simulator)
        self.score_names = tuple(_declared(self.task, "device_scores", ()))
        self.scorer = None if not self.score_names else WorldScores(
            self.sim, self.cloths, radii=[spacing_of(c) for c in self.cloths] if "covered_area" in self.score_names
            else None)
        self.episodes = [None] * self.num_envs
        self.elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def _start_worlds(self, worlds) -> None:
        """Begin a new episode in each of ``worlds``: positions, zero velocities, free masses, pickers."""
        sim, n = self.sim, self.sim.world_particles
        worlds = [int(w) for w in worlds]
        for w in worlds:
            self.pickers.held[w] = -1  # their masses are restored below, with the whole world's
            self.episodes[w] = self.task.episode(w, self.cloths[w], self.rngs[w])
            if any(self.camera_noise):  # drawn only when asked, so noise-free streams stay as they were
                self.episodes[w]["camera_pose"] = self.observer.draw_pose(self.rngs[w], self.camera_noise)
            sim.failed.pop(w, None)
        rows = np.concatenate([np.arange(w * n, (w + 1) * n) for w in worlds])
        x = sim.state.x.numpy().copy()
        x[rows] = np.concatenate([self.episodes[w]["positions"] for w in worlds]).astype(np.float32)
        sim.state.x.assign(x)
        sim.state.v.zero_() if len(worlds) == self.num_envs else self._zero_rows(sim.state.v, rows)
        self._zero_rows(sim.control.pin_velocity, rows)
        sim._set_inverse_mass(rows, sim.model.free_inv_mass[rows])
        holding = [(w, k, int(p)) for w in worlds for k, p in enumerate(self.episodes[w]["hold"]) if p >= 0]
        if holding:
            self.pickers.hold(*zip(*holding, strict=True))
        for w in worlds:
            self.pickers.position[w] = self.episodes[w]["pickers"]
            self.elapsed[w] = 0
            self._autoreset[w] = False
        if self.scorer is not None and self.scorer.softgym:  # SoftGym's particle radius, as the episode says
            self.scorer.set_radius(worlds, [self.episodes[w]["radius"] for w in worlds])
        if self.arms is not None:  # the arms move to the pickers' starts; those become the tips they reach
            self.arms.start(self, worlds)
        measures = self._measure(worlds)
        for w, m in zip(worlds, measures, strict=True):
            self.episodes[w]["initial_performance"] = m["performance"]

    @staticmethod
    def _zero_rows(array, rows) -> None:
        values = array.numpy().copy()
        values[rows] = 0.0
        array.assign(values)

    def _measure(self, worlds) -> list:
        """The task's measures of ``worlds``; a task with ``device_scores`` gets them for every world from one
        pass of the kernels (warp_cloth.envs.scoring) instead of its numpy functions per world."""
        if self.scorer is not None:
            scores = {k: v.tolist() for k, v in self.scorer.scores(self.score_names).items()}  # floats, as numpy's
            return [self.task.measure(None, self.episodes[w], {k: v[w] for k, v in scores.items()}) for w in worlds]
        x = self.sim.positions().astype(np.float64)
        n = self.sim.world_particles
        if _declared(self.task, "measure_worlds", None) is not None:  # the task's numpy for all worlds at once
            worlds = np.asarray(worlds, dtype=np.int64)
            return self.task.measure_worlds(x.reshape(self.num_envs, n, 3)[worlds], [self.episodes[w] for w in worlds])
        return [self.task.measure(x[w * n:(w + 1) * n], self.episodes[w]) for w in worlds]

    # --- the Gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        """Start an episode in every world; ``seed`` (an int, or one per world) redraws every world's towel and
        random stream. Returns ``(observations, infos)``."""
        if seed is None and self.sim is None:
            seed = self.default_seed
        if seed is not None or self.sim is None:
            self._build(seed)
        self._start_worlds(range(self.num_envs))
        return self.observer.observe(self), self._infos(self._measure(range(self.num_envs)))

    def step(self, actions):
        """Apply one action per world (shape ``action_space.shape``); returns obs, rewards, terminations,
        truncations, infos (each batched over the worlds)."""
        if self.sim is None:
            raise ConfigurationError("call reset() before step()")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != self.action_space.shape or not np.all(np.isfinite(actions)):
            raise ConfigurationError(f"actions must be finite with shape {self.action_space.shape}, got "
                                     f"{actions.shape}")
        restarting = self._autoreset.copy()
        low, high = self.single_action_space.low.astype(np.float64), self.single_action_space.high.astype(np.float64)
        act(self, np.clip(actions, low, high))
        worlds = range(self.num_envs)
        measures = self._measure(worlds)
        rewards = np.array([m["performance"] for m in measures], dtype=np.float64)
        self.elapsed += 1
        infos = self._infos(measures)
        terminated = infos["success"] & self.task.terminate_on_success
        diverged = np.array([w in self.sim.failed for w in worlds])
        truncated = (self.elapsed >= self.max_episode_steps) | diverged
        if restarting.any():
            self._start_worlds(np.flatnonzero(restarting))
            fresh = self._infos(self._measure(worlds))
            for key, value in fresh.items():
                mask = restarting.reshape(-1, *[1] * (np.ndim(value) - 1))  # per-arm infos are (W, A, ...)
                infos[key] = np.where(mask, value, infos[key]) if not key.startswith("_") else value
            rewards[restarting] = 0.0
            terminated[restarting] = False
            truncated[restarting] = False
        infos["diverged"], infos["_diverged"] = diverged & ~restarting, np.ones(self.num_envs, dtype=bool)
        self._autoreset = terminated | truncated
        return self.observer.observe(self), rewards, terminated, truncated, infos

    def _infos(self, measures) -> dict:
        infos = {}
        for key in measures[0]:
            infos[key] = np.array([m[key] for m in measures], dtype=np.float64)
        performance = infos["performance"]
        initial = np.array([e.get("initial_performance", p) for e, p in zip(self.episodes, performance, strict=True)])
        best = np.array([self.task.best_performance(e) for e in self.episodes], dtype=np.float64)
        normalized = _normalized(performance, initial, best)
        infos["normalized_performance"] = normalized
        infos["success"] = np.array([self.task.success(m, v) for m, v in zip(measures, normalized, strict=True)],
                                    dtype=bool)
        infos["elapsed_steps"] = self.elapsed.copy()
        for key in list(infos):
            infos[f"_{key}"] = np.ones(self.num_envs, dtype=bool)
        if self.arms is not None:
            infos.update(self.arms.infos())
        return infos

    def render(self):
        """One image per world from the top-down camera: ``render_mode="rgb_array"``, (S, S, 3) uint8 shaded by
        height; ``"depth_array"``, (S, S) float32 depth [m]. Returns a tuple (as SyncVectorEnv does)."""
        if self.render_mode is None or self.sim is None:
            return None
        images = self.observer.render_all(self, self.render_size)
        if self.render_mode == "depth_array":
            return tuple(images)
        return tuple(_shade(image) for image in images)

    def close_extras(self, **kwargs):
        self.sim = None
        self.pickers = None
        self.scorer = None


def _arms(task, action_mode: str, num_envs: int, device, arm, arm_bases, max_displacement):
    """The gripper action's arms, or None for the other modes (which refuse the arms' keywords)."""
    if action_mode != "gripper":
        for name, value in (("arm", arm), ("arm_bases", arm_bases), ("max_displacement", max_displacement)):
            if value is not None:
                raise ConfigurationError(f'{name} is for action="gripper" (the arms); action={action_mode!r} has none')
        return None
    from .gripper_action import GripperArms

    return GripperArms(task, num_envs, device, arm="UR5" if arm is None else arm, arm_bases=arm_bases,
                       max_displacement=max_displacement)


def _declared(task, name: str, default):
    """A task's ``device_scores`` or ``measure_worlds`` only where declared beside its ``measure`` (a subclass
    that overrides ``measure`` without them is measured by its own ``measure``, world by world)."""
    for cls in type(task).__mro__:
        if "measure" in vars(cls):
            return vars(cls).get(name, default)
    return default


def _camera_noise(value) -> tuple:
    from .._validate import check_number

    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ConfigurationError(f"camera_noise must be a (position [m], angle [rad]) pair of standard deviations, "
                                 f"got {value!r}")
    return (check_number("camera_noise[0]", value[0], 0.0, unit="m"),
            check_number("camera_noise[1]", value[1], 0.0, 0.5, unit="rad"))


def _normalized(performance: np.ndarray, initial: np.ndarray, best: np.ndarray) -> np.ndarray:
    """rewards.normalized_performance of every world at once (W,): the same float64 operations."""
    denominator = best - initial
    nonzero = denominator != 0.0
    return np.where(nonzero, (performance - initial) / np.where(nonzero, denominator, 1.0), 0.0)


def _shade(depth: np.ndarray) -> np.ndarray:
    """An RGB image of a depth image: near is bright, nothing seen is black."""
    hit = depth > 0
    image = np.zeros(depth.shape + (3,), dtype=np.uint8)
    if hit.any():
        near, far = depth[hit].min(), depth[hit].max()
        level = 1.0 - (depth - near) / max(far - near, 1e-9)
        grey = (60 + 195 * np.clip(level, 0.0, 1.0)).astype(np.uint8)
        image[hit] = np.stack([grey, grey, (0.8 * grey).astype(np.uint8)], axis=-1)[hit]
    return image
