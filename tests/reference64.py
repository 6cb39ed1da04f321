"""A float64 numpy twin of the symplectic-Euler step (springs, drag, gravity, pins, ground, Provot).

A test oracle, not product code: it follows the kernels' algorithm step for step (same spring
sums up to order, same colour-by-colour strain-limit sweeps, same ground projection) in double
precision, so the difference from the float32 Simulator is float32's rounding and its growth.
"""

import itertools

import numpy as np

__all__ = ["DoublePrecisionReference"]


def _distances(points: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points[pairs[:, 1]] - points[pairs[:, 0]], axis=1)


class DoublePrecisionReference:
    """Symplectic Euler on a finalized ``Model`` (one world, no colliders or self-collision) in float64."""

    def __init__(self, model, positions, *, dt: float, strain_limit: float | None, iterations: int, wind=(0, 0, 0),
                 physics: dict | None = None):
        """``physics`` replaces what the Model derived with the test's own float64 values, so the oracle
        does not share the library's derivation: "rest_positions" (n, 3) gives every rest length
        (springs and strain-limit set) as the distance between its ends, "stiffness", "damping" (per
        spring, in ``model.spring_pairs_host`` order), "inv_mass" and "drag" (per particle, 0 = pinned)."""
        physics = physics or {}
        self.dt = float(dt)
        self.pairs = model.spring_pairs_host.astype(np.int64)
        self.rest = model.spring_rest_length.numpy().astype(np.float64)
        self.k = model.spring_stiffness_host.astype(np.float64)
        self.kd = model.spring_damping_host.astype(np.float64)
        self.inv_mass = model.inv_mass_host.astype(np.float64)
        self.drag = model.drag.numpy().astype(np.float64) if model.drag_enabled else np.zeros(len(self.inv_mass))
        rest_positions = physics.get("rest_positions")
        if rest_positions is not None:
            rest_positions = np.asarray(rest_positions, dtype=np.float64)
            self.rest = _distances(rest_positions, self.pairs)
        for name, attribute in (("stiffness", "k"), ("damping", "kd"), ("inv_mass", "inv_mass"), ("drag", "drag")):
            if name in physics:
                setattr(self, attribute, np.asarray(physics[name], dtype=np.float64).copy())
        self.free = self.inv_mass > 0.0
        self.gravity = np.array([model.gravity[0], model.gravity[1], model.gravity[2]], dtype=np.float64)
        self.wind = np.asarray(wind, dtype=np.float64)
        self.ground = bool(model.ground_enabled)
        self.floor = model.ground_height + model.contact_radius
        self.friction = model.ground_friction
        self.max_stretch = None if strain_limit is None else 1.0 + strain_limit
        self.iterations = iterations
        limit = model.limit_indices.numpy().astype(np.int64)
        limit_rest = model.limit_rest_length.numpy().astype(np.float64)
        if rest_positions is not None:
            limit_rest = _distances(rest_positions, limit)
        starts = model.limit_color_starts
        self.colours = [(limit[a:b], limit_rest[a:b]) for a, b in itertools.pairwise(starts)]
        self.x = np.asarray(positions, dtype=np.float64).copy()
        self.v = np.zeros_like(self.x)

    def _ground(self, x, v):
        if not self.ground:
            return
        below = x[:, 2] < self.floor
        x[below, 2] = self.floor
        falling = below & (v[:, 2] < 0.0)
        if not falling.any():
            return
        tangential = v[falling].copy()
        tangential[:, 2] = 0.0
        speed = np.linalg.norm(tangential, axis=1)
        loss = -self.friction * v[falling, 2]
        scale = np.where(speed <= loss, 0.0, 1.0 - loss / np.where(speed > 0.0, speed, 1.0))
        v[falling] = tangential * scale[:, None]

    def step(self):
        x, v, dt = self.x, self.v, self.dt
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        d = x[j] - x[i]
        length = np.linalg.norm(d, axis=1)
        direction = d / np.where(length > 0.0, length, 1.0)[:, None]
        magnitude = self.k * (length - self.rest) + self.kd * np.einsum("ij,ij->i", v[j] - v[i], direction)
        force = np.zeros_like(x)
        np.add.at(force, i, direction * magnitude[:, None])
        np.add.at(force, j, -direction * magnitude[:, None])
        force += self.drag[:, None] * (self.wind - v)
        acceleration = force * self.inv_mass[:, None] + self.gravity
        v1 = np.where(self.free[:, None], v + acceleration * dt, 0.0)
        x1 = np.where(self.free[:, None], x + v1 * dt, x)
        self._ground(x1, v1)
        if self.max_stretch is not None:
            predicted = x1.copy()
            w = self.inv_mass
            for _ in range(self.iterations):
                for springs, rest in self.colours:
                    a, b = springs[:, 0], springs[:, 1]
                    d = x1[b] - x1[a]
                    length = np.linalg.norm(d, axis=1)
                    w_sum = w[a] + w[b]
                    limit = self.max_stretch * rest
                    over = (length > limit) & (w_sum > 0.0)
                    if not over.any():
                        continue
                    a, b, d, length, w_sum, limit = a[over], b[over], d[over], length[over], w_sum[over], limit[over]
                    correction = d * ((length - limit) / (length * w_sum))[:, None]
                    x1[a] += correction * w[a][:, None]
                    x1[b] -= correction * w[b][:, None]
            v1[self.free] += (x1[self.free] - predicted[self.free]) / dt
            self._ground(x1, v1)
        self.x, self.v = x1, v1
