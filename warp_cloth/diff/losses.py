"""Losses on a run's particle positions for ``value_and_grad``: positions, keypoints, Chamfer distance to points.

A loss is evaluated at chosen times of the run (``times`` [s], each rounded to the nearest step;
default: the end) and averaged over them. Losses add and scale (``PositionLoss(a) + 0.1 *
ChamferLoss(b)``). Each reduces to terms ``weight |x[particle] - target|^2`` (kernels/diff_loss.py),
so its gradient is exact; Chamfer's matching (nearest neighbours) is redone at every evaluation and
differentiated as fixed pairs, the usual subgradient of a minimum.
"""

from __future__ import annotations

import numpy as np

from .._validate import check_number
from ..errors import ConfigurationError

__all__ = ["ChamferLoss", "KeypointLoss", "Loss", "PositionLoss"]


class Loss:
    """A scalar function of a run's positions (subclasses give ``_world_terms``); ``a + b``, ``c * a`` add, scale."""

    scale = 1.0

    def __add__(self, other) -> Loss:
        if not isinstance(other, Loss):
            return NotImplemented
        return _SumLoss([self, other])

    def __mul__(self, factor) -> Loss:
        factor = check_number("loss factor", factor)
        return _SumLoss([self], factor)

    __rmul__ = __mul__

    def terms(self, cloth, offset: int, steps: int, dt: float) -> list:
        """This loss for one world whose particles start at ``offset``: ``SquaredTerms`` and ``ChamferTerms``."""
        return [term.scaled(self.scale) for term in self._world_terms(cloth, offset, steps, dt)]

    def _world_terms(self, cloth, offset, steps, dt) -> list:
        raise NotImplementedError


class _SumLoss(Loss):
    def __init__(self, parts: list, scale: float = 1.0):
        self.parts, self.scale = parts, scale

    def _world_terms(self, cloth, offset, steps, dt):
        return [term for part in self.parts for term in part.terms(cloth, offset, steps, dt)]


class SquaredTerms:
    """Terms ``weight |x[particle] - target|^2`` at ``step``: particle (k,) global, target (k, 3), weight (k,)."""

    def __init__(self, step: int, particle, target, weight):
        self.step, self.particle, self.target, self.weight = step, particle, target, weight

    def scaled(self, factor: float) -> SquaredTerms:
        return SquaredTerms(self.step, self.particle, self.target, self.weight * factor)


class ChamferTerms:
    """Chamfer distance of one world's particles to ``points`` (m, 3) at ``step``, each half weighted as given."""

    def __init__(self, step: int, points, particle_weight: float, point_weight: float):
        self.step, self.points = step, points
        self.particle_weight, self.point_weight = particle_weight, point_weight

    def scaled(self, factor: float) -> ChamferTerms:
        return ChamferTerms(self.step, self.points, self.particle_weight * factor, self.point_weight * factor)


def _steps_of(times, steps: int, dt: float) -> list:
    """Times [s] (None: the end) as step indices 0..steps."""
    if times is None:
        return [steps]
    values = np.asarray(times, dtype=object).reshape(-1)
    if values.size == 0:
        raise ConfigurationError("times must name at least one time [s], or be None for the end of the run")
    duration = steps * dt
    out = []
    for t in values:
        t = check_number("times", t, low=0.0)
        if t > duration * (1.0 + 1e-9):
            raise ConfigurationError(f"times has {t:g} s, after the run's end ({duration:g} s)")
        out.append(min(round(t / dt), steps))
    return out


def _per_time(name: str, values, times, shape: tuple) -> np.ndarray:
    """``values`` as (T, *shape) float64: one array for every time, or one per time."""
    array = np.asarray(values, dtype=np.float64)
    count = 1 if times is None else int(np.size(times))
    if array.shape == shape:
        array = np.broadcast_to(array, (count, *shape))
    if array.shape != (count, *shape):
        raise ConfigurationError(f"{name} must have shape {shape} or ({count}, {', '.join(map(str, shape))}) "
                                 f"(one per time), got {np.shape(values)}")
    if not np.all(np.isfinite(array)):
        raise ConfigurationError(f"{name} must be finite")
    return array


class PositionLoss(Loss):
    """Mean squared distance [m^2] of particles to target positions, averaged over ``times``.

    ``(1 / T k) sum_t sum_p |x_p(t) - target_t,p|^2``. target: (k, 3) [m], or (T, k, 3) for T times;
    particles: indices and/or point names (default every particle, k = n); times: [s] (default the end).
    """

    def __init__(self, target, *, times=None, particles=None):
        self.target, self.times, self.particles = target, times, particles

    def _world_terms(self, cloth, offset, steps, dt):
        chosen = np.arange(cloth.particle_count) if self.particles is None \
            else cloth.indices(self.particles, "particles")
        if chosen.size == 0:
            raise ConfigurationError("particles is empty: name at least one particle")
        target = _per_time("target", self.target, self.times, (len(chosen), 3))
        step_list = _steps_of(self.times, steps, dt)
        weight = np.full(len(chosen), 1.0 / (len(step_list) * len(chosen)))
        return [SquaredTerms(step, chosen + offset, target[k], weight) for k, step in enumerate(step_list)]


class KeypointLoss(PositionLoss):
    """Mean squared distance [m^2] of named points (a towel's corners, a shirt's shoulders) to their targets.

    named_points: point names and/or particle indices (k of them); targets: (k, 3) [m] or (T, k, 3).
    """

    def __init__(self, named_points, targets, *, times=None):
        if named_points is None or (not isinstance(named_points, str) and len(np.atleast_1d(named_points)) == 0):
            raise ConfigurationError("named_points must name at least one point (a name or a particle index)")
        super().__init__(targets, times=times, particles=named_points)


class ChamferLoss(Loss):
    """Symmetric Chamfer distance [m^2] between the cloth's particles and a point cloud, averaged over ``times``.

    ``mean_p min_q |x_p - y_q|^2 + mean_q min_p |x_p - y_q|^2``. points: (m, 3) [m], or a list of
    T clouds (one per time). Brute force: m n work per evaluation.
    """

    def __init__(self, points, *, times=None):
        self.points, self.times = points, times

    def _world_terms(self, cloth, offset, steps, dt):
        step_list = _steps_of(self.times, steps, dt)
        clouds = self.points if isinstance(self.points, (list, tuple)) and self.times is not None \
            and len(self.points) == len(step_list) and np.ndim(self.points[0]) == 2 else [self.points] * len(step_list)
        terms = []
        for step, cloud in zip(step_list, clouds, strict=True):
            cloud = np.asarray(cloud, dtype=np.float64)
            if cloud.ndim != 2 or cloud.shape[1] != 3 or len(cloud) == 0 or not np.all(np.isfinite(cloud)):
                raise ConfigurationError(f"points must be a non-empty (m, 3) array of finite positions [m] (or one "
                                         f"per time), got shape {np.shape(cloud)}")
            count = len(step_list)
            terms.append(ChamferTerms(step, cloud, 1.0 / (count * cloth.particle_count), 1.0 / (count * len(cloud))))
        return terms
