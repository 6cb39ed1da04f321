"""The environments' tasks on a towel: ClothFlatten, ClothFold and ClothDrop after SoftGym's, and the paper's Hang.

A task says what each world's towel is (size and material drawn per world from its own random
stream), where an episode starts, and how it is scored. Scores follow SoftGym's functions (cited
per task; warp_cloth.envs.rewards holds them); SoftGym defines no success, so ours is stated per
task. SoftGym is y-up and its towel 0.6 m wide: lengths it fixes in metres are scaled here by
``scale = width / 0.6`` so a smaller towel gets the same set-up.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from .._validate import check_bool, check_int, check_number
from ..errors import ConfigurationError
from ..materials import PRESETS, Material
from ..scene import Scene
from ..tasks import coverage
from . import rewards
from .garments import DEFAULT_WIDTH, KEYPOINTS, build, check_garment, flat_size, mirror_groups, spacing_of

__all__ = ["TASKS", "ClothDrop", "ClothFlatten", "ClothFold", "Hang", "Task"]

SOFTGYM_WIDTH = 0.6  # [m] SoftGym's default cloth is int(0.6 / 0.00625) particles of 0.00625 m


def _range(name: str, value, low: float = 0.0) -> tuple:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ConfigurationError(f"{name} must be a (low, high) pair of numbers, got {value!r}")
    a = check_number(f"{name}[0]", value[0], low, low_open=True)
    b = check_number(f"{name}[1]", value[1], a)
    return a, b


class Task:
    """What every towel task shares. Options (all keywords of ``wc.envs.make``):

    garment: "towel", "shirt" or "pants" (warp_cloth.envs.garments; not every task takes every one).
    width, height, spacing: the towel [m] (a width x height lattice, particle (i, j) = j nx + i); for a
    shirt or pants, width is the garment's overall width (default 0.5 m shirt, 0.3 m pants) and height unused.
    material: a Material or a preset name ("cotton", "denim", "silk", "seed_table_i").
    size_range: each world's towel is scaled by a factor drawn from this range (same particle count).
    stiffness_range: each world's spring stiffnesses are scaled by a factor drawn from this range.
    max_episode_steps: steps before an episode is truncated (SoftGym's ``horizon``).
    success_threshold: success when ``normalized_performance`` reaches it.
    terminate_on_success: end the episode when it succeeds (SoftGym never ends one early).
    lift_height: how high [m] a "pick_place" action lifts what it picks (default 0.1 m x scale).
    """

    name = "Task"
    pickers = 2  # SoftGym's cloth environments default to num_picker=2
    supports_pick_place = True
    garments = ("towel", "shirt", "pants")

    def __init__(self, *, garment: str = "towel", width: float | None = None, height: float = 0.3,
                 spacing: float = 0.03, material="cotton",
                 size_range=(1.0, 1.0), stiffness_range=(1.0, 1.0), max_episode_steps: int | None = None,
                 success_threshold: float = 0.8, terminate_on_success: bool = False, lift_height: float | None = None):
        self.garment = check_garment(garment)
        if self.garment not in self.garments:
            raise ConfigurationError(f"garment: {self.name} takes {list(self.garments)}, got {garment!r}")
        width = DEFAULT_WIDTH[self.garment] if width is None else width
        self.width = check_number("width", width, 0.0, low_open=True, unit="m")
        self.height = check_number("height", height, 0.0, low_open=True, unit="m")
        self.spacing = check_number("spacing", spacing, 0.0, min(self.width, self.height) / 2, low_open=True,
                                    unit="m")
        if isinstance(material, str):
            if material not in PRESETS:
                raise ConfigurationError(f"material must be a Material or one of {sorted(PRESETS)}, got {material!r}")
            material = PRESETS[material]
        if not isinstance(material, Material):
            raise ConfigurationError(f"material must be a warp_cloth.Material or a preset name, got {material!r}")
        self.material = material
        self.size_range = _range("size_range", size_range)
        self.stiffness_range = _range("stiffness_range", stiffness_range)
        self.max_episode_steps = None if max_episode_steps is None else check_int(
            "max_episode_steps", max_episode_steps, low=1)
        self.success_threshold = check_number("success_threshold", success_threshold)
        self.terminate_on_success = check_bool("terminate_on_success", terminate_on_success)
        self.scale = self.width / SOFTGYM_WIDTH
        self.lift_height = 0.1 * self.scale if lift_height is None else check_number(
            "lift_height", lift_height, 0.0, low_open=True, unit="m")

    # --- the worlds -----------------------------------------------------------------------------
    def world_cloth(self, rng: np.random.Generator):
        """A towel for one world, flat on the floor (z = 0), centred on the origin, size and stiffness drawn."""
        size = rng.uniform(*self.size_range)
        stiffness = rng.uniform(*self.stiffness_range)
        m = self.material
        material = dataclasses.replace(m, k_structural=m.k_structural * stiffness, k_shear=m.k_shear * stiffness,
                                       k_bending=m.k_bending * stiffness)
        return build(self.garment, self.width * size, self.height * size, self.spacing * size, material)

    @staticmethod
    def scene(cloth) -> Scene:
        """A world: the towel on a floor at z = 0 with friction 0.5."""
        return Scene(cloth, ground=True, ground_height=0.0, ground_friction=0.5)

    def keypoints(self, cloth) -> np.ndarray:
        """The garment's named points (warp_cloth.envs.garments.KEYPOINTS); a towel's are SoftGym's
        ``ClothEnv._get_key_point_idx``: the corners 0, nx (ny - 1), nx - 1, nx ny - 1."""
        return cloth.indices(list(KEYPOINTS[self.garment]))

    def workspace(self) -> tuple:
        """The pickers' box (low (3,), high (3,)) [m]: SoftGym's pickerpickplace box, (-0.5, 0, -0.5) to
        (0.5, 0.3, 0.5) for its 0.6 m cloth, scaled (and by the largest size drawn), z up."""
        reach = 0.5 * self.scale * self.size_range[1]
        if self.garment != "towel":  # a garment's longer side: its legs or hem must be in reach too
            reach *= max(self.flat_size()) / self.width
        return np.array([-reach, -reach, 0.0]), np.array([reach, reach, 0.3 * self.scale * self.size_range[1]])

    def flat_size(self) -> tuple:
        """(width, length) [m] of the flat garment at the task's size (before ``size_range``)."""
        return flat_size(self.garment, self.width, self.height)

    def diagonal(self) -> float:
        """The flat garment's bounding-box diagonal [m] at the largest size drawn."""
        return float(np.hypot(*self.flat_size())) * self.size_range[1]

    def camera_height(self) -> float:
        """Height [m] of the top-down camera over the origin."""
        size = max(self.width, self.height) if self.garment == "towel" else max(self.flat_size())
        return 2.2 * size * self.size_range[1]

    def prepare(self, cloths: list, rngs: list, make_simulator) -> None:
        """Work done once per seeded reset for every world (SoftGym's ``generate_env_variation``)."""

    def episode(self, world: int, cloth, rng: np.random.Generator) -> dict:
        """An episode's start for one world: ``positions`` (n, 3) [m], ``pickers`` (P, 3) [m], ``hold`` (P,)
        (a particle each picker holds from the start, or -1), plus what ``measure`` needs."""
        raise NotImplementedError

    def measure(self, positions: np.ndarray, episode: dict) -> dict:
        """The task's measures of one world's particles (n, 3): at least ``performance``."""
        raise NotImplementedError

    def best_performance(self, episode: dict) -> float:
        """The performance of a perfect end state (the normaliser of ``normalized_performance``)."""
        return 0.0

    def success(self, measures: dict, normalized: float) -> bool:
        """Whether a world's state counts as success (ours: SoftGym defines none)."""
        return normalized >= self.success_threshold


def _lattice_spacing(cloth) -> float:
    return spacing_of(cloth)


class ClothFlatten(Task):
    """Spread a crumpled towel flat. SoftGym's ``ClothFlattenEnv`` (softgym/envs/cloth_flatten.py).

    Start: ``generate_env_variation``: the towel lies flat, a random particle is lifted
    ``lift_range`` x the towel's width (SoftGym: 0.5-1.0 m for its 0.375-0.75 m cloths, so that the
    cloth hangs clear of the floor) and held until the cloth hangs, then dropped
    and left to settle, and the cloth is centred; ``variations`` such starts are made per world at
    each seeded reset and each episode draws one. SoftGym's FleX cloth (0.00625 m particles, always
    self-colliding) lands crumpled; our coarse lattice without self-collision lands flat about a
    third of the time (30-38 % of sampled starts had coverage >= 0.8, with or without self-collision
    during the drop), so a start that already counts as a success is dropped again, up to
    ``redraws`` times (ours; 0 gives SoftGym's procedure alone). Reward: the covered area [m^2]
    (``_get_current_covered_area``, rewards.covered_area, particle radius = the lattice spacing);
    ``normalized_performance`` against the flat towel's area (``_set_to_flatten``). SoftGym's area
    counts a margin of one radius round every particle, which a coarse lattice turned askew inflates
    (a 0.3 m towel at 0.03 m spacing turned 45 degrees scores ~1.4 x flat), so success (ours) reads
    ``coverage``, the union of the faces seen from above (wc.tasks.coverage) over the flat area:
    success when it is >= ``success_threshold`` (default 0.8).
    """

    name = "ClothFlatten"

    def __init__(self, *, variations: int = 4, lift_range=(1.2, 1.8), redraws: int = 4, **options):
        super().__init__(**options)
        self.variations = check_int("variations", variations, low=1)
        self.lift_range = _range("lift_range", lift_range)
        self.redraws = check_int("redraws", redraws, low=0)
        self._pool: list = []

    def prepare(self, cloths, rngs, make_simulator) -> None:
        """Every world's ``variations`` starts; a start that already counts as a success is redrawn (up to
        ``redraws`` rounds, from the world's own stream), so no episode begins flattened."""
        pool = [[None] * self.variations for _ in cloths]
        todo = [(w, v) for w in range(len(cloths)) for v in range(self.variations)]
        for round_ in range(self.redraws + 1):
            starts = self._drop([cloths[w] for w, _ in todo], [rngs[w] for w, _ in todo], make_simulator)
            again = []
            for (w, v), start in zip(todo, starts, strict=True):
                pool[w][v] = start
                if round_ < self.redraws and self._already_flat(cloths[w], start):
                    again.append((w, v))
            todo = again
            if not todo:
                break
        self._pool = [np.stack(starts) for starts in pool]

    def _already_flat(self, cloth, start) -> bool:
        faces_area = rewards.flat_measures(cloth, _lattice_spacing(cloth))[1]
        return coverage(cloth, start) / faces_area >= self.success_threshold

    def _drop(self, cloths, rngs, make_simulator) -> list:
        """SoftGym's ``generate_env_variation`` for one start per (cloth, rng): lift a random particle, hang,
        drop, settle, centre. Returns the starts' positions, (n, 3) [m] each."""
        scenes, lifts, particles = [], [], []
        for cloth, rng in zip(cloths, rngs, strict=True):
            scenes.append(self.scene(cloth))
            particles.append(int(rng.integers(cloth.particle_count)))
            lifts.append(rng.uniform(*self.lift_range) * np.ptp(cloth.positions[:, 0]))
        sim = make_simulator(scenes)
        n = sim.world_particles
        held = np.arange(len(scenes)) * n + np.asarray(particles)
        lift_time, hang_time, settle_time = 0.5, 0.5, 1.0
        substeps = max(1, round(lift_time / sim.dt))
        sim._set_inverse_mass(held, 0.0)
        velocity = np.zeros((sim.model.particle_count, 3), dtype=np.float32)
        velocity[held, 2] = np.asarray(lifts) / (substeps * sim.dt)
        sim.control.pin_velocity.assign(velocity)
        sim.step(substeps)
        sim.control.pin_velocity.zero_()
        sim.step(max(1, round(hang_time / sim.dt)))
        sim._set_inverse_mass(held, sim.model.free_inv_mass[held])
        sim.step(max(1, round(settle_time / sim.dt)))
        sim.check()
        x = sim.positions().astype(np.float64).reshape(len(scenes), n, 3)
        x[:, :, :2] -= x[:, :, :2].mean(axis=1, keepdims=True)  # SoftGym's center_object
        if sim.failed:
            raise ConfigurationError(f"ClothFlatten: the crumpling drop diverged ({next(iter(sim.failed.values()))})")
        return list(x)

    def episode(self, world, cloth, rng) -> dict:
        start = self._pool[world][int(rng.integers(self.variations))]
        radius = _lattice_spacing(cloth)
        flat_area, faces_area = rewards.flat_measures(cloth, radius)
        center = 0.5 * (start.min(axis=0) + start.max(axis=0))
        pickers = np.array([[center[0] + dx, center[1], 0.2 * self.scale] for dx in
                            np.linspace(-0.1, 0.1, self.pickers) * self.scale])
        return {"positions": start, "pickers": pickers, "hold": np.full(self.pickers, -1),
                "radius": radius, "flat_area": flat_area, "cloth": cloth, "faces_area": faces_area}

    device_scores = ("covered_area", "coverage")  # [m^2] the env scores every world at once (envs/scoring.py)

    def measure(self, positions, episode, scores=None) -> dict:
        area = rewards.covered_area(positions, episode["radius"]) if scores is None else scores["covered_area"]
        cover = coverage(episode["cloth"], positions) if scores is None else scores["coverage"]
        return {"performance": area, "coverage": cover / episode["faces_area"]}

    def best_performance(self, episode) -> float:
        return episode["flat_area"]

    def success(self, measures, normalized) -> bool:
        return measures["coverage"] >= self.success_threshold


class ClothFold(Task):
    """Fold a flat towel in half, its left half (columns i < nx / 2) onto its right. SoftGym's ``ClothFoldEnv``.

    Start: ``generate_env_variation``: flat, centred, turned about the vertical by an angle drawn in
    +-``rotation`` [rad] (SoftGym: +-pi/4). Reward: ``compute_reward`` (rewards.fold_measures):
    ``-(mean |x_a - x_b| + 1.2 mean |x_b - x_b(start)|)`` over the halves of ``_reset``. Success (ours):
    normalized performance >= ``success_threshold`` (default 0.8).
    """

    name = "ClothFold"

    def __init__(self, *, rotation: float = np.pi / 4, **options):
        super().__init__(**options)
        self.rotation = check_number("rotation", rotation, 0.0, np.pi, unit="rad")

    def episode(self, world, cloth, rng) -> dict:
        angle = rng.uniform(-self.rotation, self.rotation) if self.rotation > 0 else 0.0
        c, s = np.cos(angle), np.sin(angle)
        start = cloth.positions.astype(np.float64) @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        left = start[self.keypoints(cloth)[:2]].mean(axis=0)  # SoftGym: above the middle of p1 and p2
        pickers = np.array([[left[0], left[1] + dy, 0.1 * self.scale] for dy in
                            np.linspace(-0.05, 0.05, self.pickers) * self.scale])
        lattice = cloth.lattice
        groups = rewards.fold_groups(lattice.nx, lattice.ny) if lattice is not None else mirror_groups(cloth)
        return {"positions": start, "pickers": pickers, "hold": np.full(self.pickers, -1), "start": start,
                "groups": groups}

    def measure(self, positions, episode) -> dict:
        return rewards.fold_measures(positions, episode["start"], episode["groups"])

    def measure_worlds(self, positions, episodes) -> list:
        """``measure`` of many worlds at once, positions (W, n, 3) [m] (one topology: the same groups)."""
        m = rewards.fold_measures_worlds(positions, np.stack([e["start"] for e in episodes]), episodes[0]["groups"])
        return [dict(zip(m, values, strict=True)) for values in zip(*(v.tolist() for v in m.values()), strict=True)]


class ClothDrop(Task):
    """Lay a towel hanging from two corners flat onto a target. SoftGym's ``ClothDropEnv`` (picker actions only).

    Start: ``generate_env_variation``: the towel hangs straight down in the y-z plane at x = x_low
    (drawn in +-0.1 m x scale), its lowest row ``height_low`` (0.1-0.2 m x scale) above the floor,
    raised so its top is at least 0.5 m x scale up (``_set_to_vertical``), the pickers holding the
    top corners (``_get_drop_point_idx``). Target: the flat towel from x = 0 to +x, centred in y
    (``_get_flat_pos``). Reward: ``-mean |x - target|`` (``_get_current_dist``). Success (ours):
    normalized performance >= ``success_threshold`` (default 0.8).
    """

    name = "ClothDrop"
    supports_pick_place = False
    garments = ("towel",)  # the target is SoftGym's flat rectangle, laid out row by row

    def workspace(self) -> tuple:
        low, high = super().workspace()
        high[2] = (0.5 * self.scale + self.width) * self.size_range[1] + 0.1 * self.scale
        return low, high

    def camera_height(self) -> float:
        return super().camera_height() + self.workspace()[1][2]

    def episode(self, world, cloth, rng) -> dict:
        lattice = cloth.lattice
        nx, ny = lattice.nx, lattice.ny
        i = np.tile(np.arange(nx), ny)
        j = np.repeat(np.arange(ny), nx)
        across = (j - 0.5 * (ny - 1)) * lattice.spacing_j
        x_low = rng.uniform(-0.1, 0.1) * self.scale
        height_low = rng.uniform(0.1, 0.2) * self.scale
        z = (nx - 1 - i) * lattice.spacing_i + height_low
        z += max(0.0, 0.5 * self.scale - z.max())
        start = np.stack([np.full(len(i), x_low), across, z], axis=1)
        target = np.stack([i * lattice.spacing_i, across, np.full(len(i), 0.5 * cloth.material.thickness)], axis=1)
        drop = self.keypoints(cloth)[:2]
        return {"positions": start, "pickers": start[drop].copy(), "hold": np.asarray(drop), "target": target}

    def measure(self, positions, episode) -> dict:
        distance = rewards.drop_distance(positions, episode["target"])
        return {"performance": -distance, "distance": distance}


class Hang(Task):
    """The source paper's handling: one picker holds a corner of the towel lying flat and lifts it clear.

    No SoftGym task; the measures are ``wc.tasks.Hang``'s: ``hang_height`` (top to bottom [m]),
    ``hang_width`` (largest horizontal extent [m]) and ``cleared`` (the lowest particle more than a
    thickness + 1 mm above the floor, its ``cleared_table``). Start: flat and centred, the picker
    holding ``grasp`` (default the bottom_right corner, as ``wc.tasks.Hang``). Reward: how far the
    lowest particle is below clearing, ``min(z_min - clearance, 0)`` [m] (0 once it hangs clear).
    Success: cleared. Picker actions only (the picker holds from the start).
    """

    name = "Hang"
    pickers = 1
    supports_pick_place = False

    GRASPS: ClassVar[dict] = {"towel": "bottom_right", "shirt": "right_shoulder", "pants": "waist_right"}

    def __init__(self, *, grasp: str | None = None, **options):
        super().__init__(**options)
        grasp = self.GRASPS[self.garment] if grasp is None else grasp
        if grasp not in KEYPOINTS[self.garment]:
            raise ConfigurationError(f"grasp must be one of the {self.garment}'s named points "
                                     f"{list(KEYPOINTS[self.garment])}, got {grasp!r}")
        self.grasp = grasp

    def workspace(self) -> tuple:
        low, high = super().workspace()
        high[2] = 1.6 * np.hypot(*self.flat_size()) * self.size_range[1]
        return low, high

    def camera_height(self) -> float:
        return super().camera_height() + self.workspace()[1][2]

    def episode(self, world, cloth, rng) -> dict:
        start = cloth.positions.astype(np.float64)
        corner = int(cloth.indices(self.grasp)[0])
        return {"positions": start, "pickers": start[[corner]].copy(), "hold": np.array([corner]),
                "clearance": cloth.material.thickness + 1e-3}

    def measure(self, positions, episode) -> dict:
        x = np.asarray(positions, dtype=np.float64)
        horizontal = x[:, :2] - x[:, :2].mean(axis=0)
        _, _, axes = np.linalg.svd(horizontal, full_matrices=False)
        along = horizontal @ axes[0]
        lowest = float(x[:, 2].min())
        return {"performance": min(lowest - episode["clearance"], 0.0), "hang_height": float(np.ptp(x[:, 2])),
                "hang_width": float(along.max() - along.min()), "cleared": float(lowest > episode["clearance"])}

    def success(self, measures, normalized) -> bool:
        return measures["cleared"] > 0.5


TASKS = {task.name: task for task in (ClothFlatten, ClothFold, ClothDrop, Hang)}
"""The tasks ``wc.envs.make`` knows, by name (warp_cloth.envs.handling adds Unfold and Spread)."""


def _register_handling() -> None:
    from .handling import Spread, Unfold

    TASKS.update({Unfold.name: Unfold, Spread.name: Spread})


_register_handling()
