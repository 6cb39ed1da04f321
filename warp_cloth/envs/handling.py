"""The source paper's announced next steps as environments: ``Unfold`` (lowest-point regrasping) and ``Spread``.

Neither is SoftGym's. Both start, as ClothFlatten does, from a garment dropped crumpled from a
random grasp (``ClothFlatten.generate_env_variation``'s lift, hang, drop and settle), and both act
through the "picker" action only (two pickers: the two arms).
"""

from __future__ import annotations

import itertools
from typing import ClassVar

import numpy as np

from ..tasks import coverage
from .garments import KEYPOINTS, UNFOLD_TARGETS, spacing_of
from .tasks import ClothFlatten

__all__ = ["Spread", "Unfold"]


class Unfold(ClothFlatten):
    """Unfold a crumpled garment by regrasping it in the air until it hangs by two target points, spread.

    Start: the garment crumpled on the floor (a random particle lifted and hung as in ClothFlatten's
    start, then lowered to the floor while drawn sideways so it piles up: see ``prepare``), both
    pickers free above it. Targets (``garments.UNFOLD_TARGETS``): any two corners of a
    towel (adjacent or diagonal), a shirt's shoulders, the waist corners of pants. Measures, from the
    particles alone: ``cleared`` (the lowest particle above thickness + 1 mm), the pair of targets
    whose lower member is highest, ``at_top`` (both within ``top_tolerance`` x spacing of the highest
    particle) and ``width_ratio``, the hung width (the garment's horizontal extent along the line
    through the pair) over the flat width (the pair's distance in the flat garment).
    Reward: ``width_ratio`` while cleared and at the top, else 0. Success: cleared, at the top and
    ``width_ratio >= success_threshold`` (default 0.8).
    """

    name = "Unfold"
    supports_pick_place = False

    def __init__(self, *, top_tolerance: float = 1.5, variations: int = 1, **options):
        super().__init__(variations=variations, **options)
        self.top_tolerance = float(top_tolerance)

    def prepare(self, cloths, rngs, make_simulator) -> None:
        """The crumples: a random particle lifted ``lift_range`` x the width and hung (as ClothFlatten's), then
        lowered to the floor while drawn a random 0.5-1 width sideways, so the garment piles onto itself
        (dropped from a hang a coarse towel mostly lands flat), let go and settled; centred."""
        scenes, particles, lifts, sideways = [], [], [], []
        for cloth, rng in zip(cloths, rngs, strict=True):
            for _ in range(self.variations):
                scenes.append(self.scene(cloth))
                width = np.ptp(cloth.positions[:, 0])
                particles.append(int(rng.integers(cloth.particle_count)))
                lifts.append(rng.uniform(*self.lift_range) * width)
                angle, reach = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(0.5, 1.0) * width
                sideways.append(reach * np.array([np.cos(angle), np.sin(angle)]))
        sim = make_simulator(scenes)
        n = sim.world_particles
        held = np.arange(len(scenes)) * n + np.asarray(particles)
        lifts, sideways = np.asarray(lifts), np.asarray(sideways)
        sim._set_inverse_mass(held, 0.0)
        velocity = np.zeros((sim.model.particle_count, 3), dtype=np.float32)
        for duration, move in ((0.5, np.column_stack([np.zeros((len(held), 2)), lifts])), (0.5, None),
                               (0.75, np.column_stack([sideways, -lifts]))):
            substeps = max(1, round(duration / sim.dt))
            velocity[:] = 0.0
            if move is not None:
                velocity[held] = move / (substeps * sim.dt)
            sim.control.pin_velocity.assign(velocity)
            sim.step(substeps)
        sim.control.pin_velocity.zero_()
        sim._set_inverse_mass(held, sim.model.free_inv_mass[held])
        sim.step(max(1, round(1.0 / sim.dt)))
        sim.check()
        if sim.failed:
            from ..errors import ConfigurationError

            raise ConfigurationError(f"Unfold: the crumpling drop diverged ({next(iter(sim.failed.values()))})")
        x = sim.positions().astype(np.float64).reshape(len(scenes), n, 3)
        x[:, :, :2] -= x[:, :, :2].mean(axis=1, keepdims=True)
        self._pool = [x[w * self.variations:(w + 1) * self.variations] for w in range(len(cloths))]

    def hang_height(self, cloth) -> float:
        """The height [m] the script lifts a grasp to: 1.2 x the flat garment's diagonal, clear of the floor."""
        return 1.2 * float(np.hypot(*np.ptp(cloth.positions[:, :2], axis=0))) + 0.02

    def workspace(self) -> tuple:
        diagonal = self.diagonal()
        return np.array([-0.75 * diagonal, -0.75 * diagonal, 0.0]), np.array([0.75 * diagonal, 0.75 * diagonal,
                                                                               1.5 * diagonal])

    def camera_height(self) -> float:
        return super().camera_height() + self.workspace()[1][2]

    def targets(self, cloth) -> np.ndarray:
        return cloth.indices(list(UNFOLD_TARGETS[self.garment]))

    def episode(self, world, cloth, rng) -> dict:
        episode = super().episode(world, cloth, rng)
        flat = cloth.positions.astype(np.float64)
        targets = self.targets(cloth)
        episode.update({"targets": targets, "flat_targets": flat[targets],
                        "clearance": cloth.material.thickness + 1e-3, "spacing": spacing_of(cloth)})
        return episode

    def measure(self, positions, episode) -> dict:
        x = np.asarray(positions, dtype=np.float64)
        targets, flat = episode["targets"], episode["flat_targets"]
        heights = x[targets, 2]
        pairs = list(itertools.combinations(range(len(targets)), 2))
        a, b = max(pairs, key=lambda p: min(heights[p[0]], heights[p[1]]))
        top = x[:, 2].max()
        at_top = min(heights[a], heights[b]) >= top - self.top_tolerance * episode["spacing"]
        cleared = x[:, 2].min() > episode["clearance"]
        line = x[targets[b], :2] - x[targets[a], :2]
        length = np.linalg.norm(line)
        along = x[:, :2] @ (line / length) if length > 0 else np.zeros(len(x))
        ratio = float(np.ptp(along) / np.linalg.norm(flat[b] - flat[a]))
        performance = ratio if (cleared and at_top) else 0.0
        return {"performance": performance, "width_ratio": ratio, "cleared": float(cleared),
                "at_top": float(at_top), "pair_a": float(targets[a]), "pair_b": float(targets[b])}

    def best_performance(self, episode) -> float:
        return 1.0

    def success(self, measures, normalized) -> bool:
        return bool(measures["cleared"] and measures["at_top"] and measures["width_ratio"] >= self.success_threshold)


class Spread(ClothFlatten):
    """Lay a crumpled garment out flat with two arms holding two of its points (our two-arm spread).

    ``wc.tasks.Spread`` as an environment: the arms hold two points of a crumpled garment from the start.

    Start: ClothFlatten's crumpled garment, picker k holding ``grasps[k]`` (default: a towel's
    bottom corners, a shirt's hem corners, the legs of pants). Reward: ``coverage``, the union of the
    faces seen from above over the flat garment's (``wc.tasks.Spread``'s metric). Success: coverage
    >= ``success_threshold`` (default 0.8). Picker actions only.
    """

    name = "Spread"
    supports_pick_place = False
    GRASPS: ClassVar[dict] = {"towel": ("bottom_left", "bottom_right"), "shirt": ("left_hem", "right_hem"),
                              "pants": ("left_leg", "right_leg")}

    def __init__(self, *, grasps=None, variations: int = 1, **options):
        super().__init__(variations=variations, **options)
        grasps = self.GRASPS[self.garment] if grasps is None else tuple(grasps)
        from ..errors import ConfigurationError

        if len(grasps) != 2 or any(g not in KEYPOINTS[self.garment] for g in grasps) or grasps[0] == grasps[1]:
            raise ConfigurationError(f"grasps must be two different named points of the {self.garment} "
                                     f"{list(KEYPOINTS[self.garment])}, got {grasps!r}")
        self.grasps = grasps

    def workspace(self) -> tuple:
        diagonal = self.diagonal()
        return np.array([-0.75 * diagonal, -0.75 * diagonal, 0.0]), np.array([0.75 * diagonal, 0.75 * diagonal,
                                                                               1.3 * diagonal])

    def episode(self, world, cloth, rng) -> dict:
        episode = super().episode(world, cloth, rng)
        held = cloth.indices(list(self.grasps))
        episode.update({"hold": held, "pickers": episode["positions"][held].copy()})
        return episode

    device_scores = ("coverage",)

    def measure(self, positions, episode, scores=None) -> dict:
        cover = coverage(episode["cloth"], positions) if scores is None else scores["coverage"]
        cover /= episode["faces_area"]
        return {"performance": cover, "coverage": cover}

    def best_performance(self, episode) -> float:
        return 1.0
