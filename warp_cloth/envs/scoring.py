"""Every world's coverage measures on the Simulator's device, in four launches (kernels/coverage.py).

``WorldScores`` gives, for all worlds of a batched Simulator at once, the two areas ClothFlatten and
Spread score with: SoftGym's covered area (``rewards.covered_area``) and the union of the faces seen
from above (``wc.tasks.coverage``). The kernels repeat the numpy functions' float64 arithmetic in
the same order without fused multiply-adds, so each world's value equals the numpy function's
bitwise (tests/test_envs_coverage.py); only a (W, 2) array comes back to the host. A world the
kernels do not rasterise (a non-finite or flat box, or a point grid larger than ``capacity``: a
cloth flung far apart) is scored by the numpy function from that world's positions alone.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import ConfigurationError
from ..kernels import coverage as kernels
from ..tasks import coverage
from .rewards import covered_area

__all__ = ["CAPACITY_SPAN", "SCORES", "WorldScores"]

SCORES = ("covered_area", "coverage")
"""The measures WorldScores computes [m^2]: SoftGym's covered area, the faces' union."""
CAPACITY_SPAN = 1.5
"""A world's point grid holds a square this many times its flat cloth's box diagonal on a side."""


def _triangles(cloth) -> np.ndarray:
    faces = np.asarray(cloth.faces)
    return faces if faces.shape[1] == 3 else np.concatenate([faces[:, [0, 1, 2]], faces[:, [0, 2, 3]]])


class WorldScores:
    """The coverage measures of the W worlds of ``sim``, one cloth per world (``cloths``, each with faces).

    ``radii``: SoftGym's particle radius [m] per world (its lattice spacing; None: covered_area is
    not computed). Call ``scores(names)`` for a dict of (W,) float64 arrays [m^2].
    """

    def __init__(self, sim, cloths, radii=None):
        worlds, n = sim.world_count, sim.world_particles
        if len(cloths) != worlds:
            raise ConfigurationError(f"cloths: WorldScores needs one cloth per world ({worlds}), got {len(cloths)}")
        self.sim = sim
        self.cloths = list(cloths)
        triangles = [_triangles(c) for c in self.cloths]
        most = max(len(t) for t in triangles)
        # a world with fewer faces repeats its first one: marking a cell twice changes nothing
        padded = np.stack([np.concatenate([t, np.repeat(t[:1], most - len(t), axis=0)]) for t in triangles])
        self.cell = np.array([0.25 * float(np.sqrt(c.areas.mean())) for c in self.cloths])  # coverage's default
        side = np.array([CAPACITY_SPAN * float(np.hypot(*np.ptp(c.positions[:, :2], axis=0))) for c in self.cloths])
        self.capacity = int(np.max(np.ceil(side / self.cell + 2.0) ** 2))
        self.radius = np.zeros(worlds) if radii is None else np.asarray(radii, dtype=np.float64).reshape(worlds)
        self.softgym = radii is not None
        device = sim.device
        self._triangles = wp.array(padded.reshape(-1, 3).astype(np.int32), dtype=wp.int32, device=device)
        self._cell = wp.array(self.cell, dtype=wp.float64, device=device)
        self._radius = wp.array(self.radius, dtype=wp.float64, device=device)
        self._low = wp.array(np.full((worlds, 2), np.inf, dtype=np.float32), dtype=float, device=device)
        self._high = wp.array(np.full((worlds, 2), -np.inf, dtype=np.float32), dtype=float, device=device)
        self._bad = wp.zeros(worlds, dtype=wp.int32, device=device)
        self._softgym_cells = wp.zeros((worlds, kernels.GRID * kernels.GRID if self.softgym else 1), dtype=wp.uint8,
                                       device=device)
        self._face_cells = wp.zeros((worlds, self.capacity), dtype=wp.uint8, device=device)
        self._counts = wp.zeros((worlds, 2), dtype=wp.int32, device=device)
        self._areas = wp.zeros((worlds, 2), dtype=wp.float64, device=device)
        self._valid = wp.zeros((worlds, 2), dtype=wp.int32, device=device)
        self.particles = n
        self.host_worlds = 0
        """How many world scores the last call left to the numpy path (0 when the kernels did them all)."""

    def set_radius(self, worlds, radii) -> None:
        """SoftGym's particle radius [m] of ``worlds`` (e.g. at an episode's start)."""
        self.radius[np.asarray(worlds, dtype=np.int64)] = radii
        self._radius.assign(self.radius)

    def scores(self, names=SCORES) -> dict:
        """{name: (W,) float64 [m^2]} for ``names`` of SCORES, every world at once."""
        names = tuple(names)
        if "covered_area" in names and not self.softgym:
            raise ConfigurationError("names: covered_area needs radii (SoftGym's particle radius per world)")
        kernels.score_worlds_launch(self.sim.state.x, self.particles, self._triangles, self._radius, self._cell,
                                    self.capacity, self.softgym and "covered_area" in names, self._low, self._high,
                                    self._bad, self._softgym_cells, self._face_cells, self._counts, self._areas,
                                    self._valid)
        areas, valid = self._areas.numpy().copy(), self._valid.numpy().astype(bool)
        out = {}
        self.host_worlds = 0
        for name, column in (("covered_area", 0), ("coverage", 1)):
            if name not in names:
                continue
            values = areas[:, column]
            for w in np.flatnonzero(~valid[:, column]):  # left to the numpy function: rare, this world only
                x = self.sim.positions(int(w)).astype(np.float64)
                values[w] = covered_area(x, self.radius[w]) if column == 0 else coverage(self.cloths[w], x)
                self.host_worlds += 1
            out[name] = values
        return out
