"""Health, per world, always on: does a run keep its contracts, and what happens when it does not.

Every frame of ``Simulator.run`` two or three small kernels (kernels/diagnostics.py) fold each world's
state into a few numbers and one readback brings them to the host:

- ``max_strain``: the largest stretch ``l / l0 - 1`` of the structural, shear and stitch springs
  (the ones strain limiting holds) with a free end. With strain limiting on, a strain above
  ``(1 + health.strain_tolerance) * tau`` (default 2 tau) is a violation: the limiter did not hold tau.
- ``max_speed`` [m/s], and ``oscillation`` [m/s]: over free particles, the largest
  ``|v| - |x(frame end) - x(frame start)| / frame time``, the speed that the frame's travel does not
  explain, sustained over two frames (the smaller of two frames' values: a grasp or one strain-limit
  correction is a one-frame spike). A particle jittering at 90 m/s within 1 cm scores ~90; steady
  motion scores ~0, uniform acceleration from rest g T / 2. Above ``health.max_oscillation`` it is a
  violation (a bounded instability the divergence check, which looks at |x| and |v| only, lets pass).
- ``energy_gain`` [J]: the largest rise over the run of the kinetic + gravitational energy of the
  particles with mass, and ``energy_budget`` [J], what may explain it: the elastic and kinetic energy
  the run started with (INITIAL_ENERGY_FACTOR = 5 times: a symplectic step near its limit misreads
  kinetic energy by up to that), gravity, wind and the drivers: ``M (g (rise of the held or pinned
  particles) + g (rise of the moving colliders) + 2 (v_drivers + |wind| + v_colliders)^2)`` with M the
  world's mass, plus ``health.energy_tolerance * M max(g, 1) L`` (L: the cloth's rest diagonal). A gain
  above the budget is a violation (the integrator is adding energy).
- ``collider_penetration`` [m]: the deepest a particle lies inside a collider; ``self_penetration`` [m]:
  with self-collision on, the thickness minus the closest distance of two particles that the contact
  pass keeps apart (measured at the end of the run on the host; None when self-collision is off).
  Above ``health.penetration_tolerance * thickness`` either is a violation.
- ``steps``: substeps this world took in the run (until it was frozen).

A violation warns (``HealthWarning``, once per world and measure in a run, naming the world, the
measure, its value and bound, and what to try), or with ``on_violation="raise"`` raises
``HealthViolation``, or with ``"freeze"`` freezes the world as ``on_divergence="freeze"`` does
(``failed``). ``report(world)`` is the ``health`` dict of ``result.world_metrics[k]``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import warp as wp

from .divergence import freeze_world
from .errors import WarpClothError
from .kernels import diagnostics as dk
from .materials import SPRING_TYPES
from .model import LIMITED_SPRING_TYPES, _spring_topology

__all__ = ["INITIAL_ENERGY_FACTOR", "HealthMonitor", "HealthViolation", "HealthWarning", "close_pairs"]


def close_pairs(x: np.ndarray, radius: float) -> tuple:
    """Index pairs (i < j) of points of ``x`` (n, 3) closer than ``radius``: a hash of cells ``radius`` wide."""
    cells = np.floor(x / radius).astype(np.int64)
    primes = np.array([73856093, 19349663, 83492791], dtype=np.int64)

    def key(c):
        return (c * primes).sum(axis=1)  # collisions only add candidates: distances decide

    order = np.argsort(key(cells), kind="stable")
    sorted_keys = key(cells)[order]
    found_i, found_j = [], []
    for offset in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).T.reshape(-1, 3):
        wanted = key(cells + offset)
        lo, hi = np.searchsorted(sorted_keys, wanted, "left"), np.searchsorted(sorted_keys, wanted, "right")
        counts = hi - lo
        if not counts.sum():
            continue
        i = np.repeat(np.arange(len(x)), counts)
        starts = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
        j = order[starts + np.arange(counts.sum())]
        keep = (i < j) & (np.linalg.norm(x[i] - x[j], axis=1) < radius)
        found_i.append(i[keep])
        found_j.append(j[keep])
    if not found_i:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    pairs = np.unique(np.stack([np.concatenate(found_i), np.concatenate(found_j)], axis=1), axis=0)
    return pairs[:, 0], pairs[:, 1]


class HealthWarning(UserWarning):
    """A world broke a contract of its run (see warp_cloth.health); the run went on."""


class HealthViolation(WarpClothError, RuntimeError):
    """A world broke a contract of its run with ``on_violation="raise"``.

    Attributes: ``world``, ``measure`` (a key of the health report), ``value``, ``bound``, ``step``.
    """

    def __init__(self, message: str, *, world: int, measure: str, value: float, bound: float, step: int):
        super().__init__(message)
        self.world, self.measure, self.value, self.bound, self.step = world, measure, value, bound, step


# A symplectic step near its stability limit reads velocities half a step off: the kinetic energy it shows
# can be up to ~5x the energy the state holds (1 / (1 - (omega dt / 2)^2) at 0.9 of the limit).
INITIAL_ENERGY_FACTOR = 5.0

_ADVICE = {
    "max_strain": "strain limiting did not hold tau: use a smaller dt, more strain_limit_iterations, or a stiffer "
                  "material",
    "oscillation": "particles jitter (a bounded instability): use a smaller dt, dt=\"auto\" or implicit_euler",
    "energy_gain": "the integrator adds energy: use a smaller dt, dt=\"auto\", symplectic_euler or implicit_euler",
    "collider_penetration": "particles tunnel into a collider: use a smaller dt or a thicker cloth",
    "self_penetration": "the cloth passes through itself: use a smaller dt or more self_collision_iterations",
}
# A collider pushing the cloth against what holds it stretches springs no limiter can shorten: an arm's
# link capsules (arm_colliders=True) lying across the cloth near a grasp do it from the first frame.
_COLLIDER_ADVICE = {
    "max_strain": "; or a collider pushes the cloth against what holds it: check that no collider (an arm's "
                  "link capsules) overlaps the cloth near a grasp or pin at the start",
}


class HealthMonitor:
    """The health measures of one Simulator's runs (``sim.health``); options from ``SimOptions.health``."""

    def __init__(self, sim, options):
        self.sim = sim
        self.on_violation = options.on_violation
        self.max_oscillation = options.max_oscillation
        self.strain_tolerance = options.strain_tolerance
        self.energy_tolerance = options.energy_tolerance
        self.penetration_tolerance = options.penetration_tolerance
        model, device, worlds = sim.model, sim.device, sim.world_count
        _, kinds = _spring_topology(sim.scene.cloth)
        limited = np.isin(kinds, [SPRING_TYPES.index(t) for t in LIMITED_SPRING_TYPES]).astype(np.int32)
        self._limited = wp.array(np.tile(limited, worlds), dtype=int, device=device)
        template = np.zeros((worlds, dk.HEALTH_SLOTS), dtype=np.float32)
        template[:, dk.HEALTH_DRIVEN_Z] = -dk.NON_FINITE
        self._template = wp.array(template.ravel(), dtype=float, device=device)
        self._measures = wp.zeros(template.size, dtype=float, device=device)
        self._frame_start = wp.zeros(model.particle_count, dtype=wp.vec3, device=device)
        n = model.world_particles
        mass = np.where(model.inv_mass_host > 0, 1.0 / np.where(model.inv_mass_host > 0, model.inv_mass_host, 1.0), 0.0)
        self._mass = mass
        self.world_mass = mass.reshape(worlds, n).sum(axis=1)
        rest = model.rest_positions.reshape(worlds, n, 3).astype(np.float64)
        self.world_size = np.linalg.norm(rest.max(axis=1) - rest.min(axis=1), axis=1)
        self.gravity = float(np.linalg.norm(np.asarray(sim.scene.gravity, dtype=np.float64)))
        self._launches: dict = {}  # id(State) -> recorded launches reading it

    # --- one run ------------------------------------------------------------------------------
    def begin(self) -> None:
        """Start a run: the energies and driver heights it is measured from (one readback)."""
        sim = self.sim
        wp.copy(self._frame_start, sim.state.x)
        start = self._measure(1.0)
        self._start = start
        self._driver_z0 = start[:, dk.HEALTH_DRIVEN_Z].astype(np.float64)
        self._collider_z0 = self._collider_last = self._collider_heights(sim.time)
        self._run_start_step = sim.steps
        self._time = sim.time
        self._frozen_at: dict = {}
        self._warned: set = set()
        w = sim.world_count
        self._max = {key: np.zeros(w) for key in ("max_strain", "max_speed", "oscillation", "energy_gain",
                                                  "collider_penetration")}
        self._last_oscillation = np.zeros(w)
        # energy the run starts with beyond gravity's: kinetic and elastic, counted INITIAL_ENERGY_FACTOR times
        self._initial = start[:, dk.HEALTH_ELASTIC] + self._kinetic(start)
        self._budget = np.zeros(w)
        self._rise = np.zeros(w)
        self._driver_speed = np.zeros(w)
        self._collider_rise = np.zeros(w)
        self._collider_speed = np.zeros(w)
        self._violations = [[] for _ in range(w)]
        self._wind = float(np.linalg.norm(sim.control.wind.numpy()[0]))

    def _measure(self, frame_time: float) -> np.ndarray:
        """This frame's measures, (worlds, HEALTH_SLOTS); the launches are recorded once per State buffer."""
        sim = self.sim
        state = sim.state
        launches = self._launches.get(id(state))
        if launches is None:
            launches = self._launches[id(state)] = self._record(state)
        wp.copy(self._measures, self._template)
        launches[0].set_param_by_name("frame_time", frame_time)
        for command in launches:
            command.launch()
        return self._measures.numpy().reshape(sim.world_count, dk.HEALTH_SLOTS).astype(np.float64)

    def _record(self, state) -> list:
        sim, model = self.sim, self.sim.model
        commands = [wp.launch(dk.measure_particle_health, dim=model.particle_count,
                              inputs=[model.inv_mass, model.gravity, model.world_particles, state.x, state.v,
                                      sim.control.inv_mass, self._frame_start, 1.0], outputs=[self._measures],
                              device=sim.device, record_cmd=True)]
        if model.spring_count:
            commands.append(wp.launch(
                dk.measure_spring_health, dim=model.spring_count,
                inputs=[model.spring_indices, model.spring_rest_length, model.spring_stiffness, self._limited,
                        model.world_particles, state.x, sim.control.inv_mass], outputs=[self._measures],
                device=sim.device,
                record_cmd=True))
        if model.colliders is not None:
            commands.append(wp.launch(dk.measure_collider_depth, dim=model.particle_count,
                                      inputs=[model.colliders, state.x, state.collider_pose],
                                      outputs=[self._measures], device=sim.device, record_cmd=True))
        return commands

    def _collider_heights(self, t: float) -> list:
        """Per world, each moving collider's translation [m] at time t."""
        return [[np.asarray(c.pose_at(t), dtype=np.float64)[:3, 3] for c in scene.colliders if c.moving]
                for scene in self.sim.scenes]

    def frame(self) -> None:
        """Measure the frame just simulated and act on any violation (after the divergence check).

        Every world's running maxima are updated as arrays (one pass for all worlds, not a Python
        loop per world: 200 ms a frame at 8192 worlds before); only worlds above a bound go through
        ``_check``. ``np.fmax`` skips a NaN measure as the scalar ``max`` did.
        """
        sim = self.sim
        frame_time = sim.time - self._time
        if frame_time <= 0.0:
            return
        m = self._measure(frame_time)
        wp.copy(self._frame_start, sim.state.x)
        colliders_now = self._collider_heights(sim.time) if sim.model.colliders_moving else None
        live = np.ones(sim.world_count, dtype=bool)
        for world in sim.failed:
            self._frozen_at.setdefault(world, sim.steps)
            live[world] = False
        best = self._max
        for measure, slot in (("max_strain", dk.HEALTH_STRAIN), ("max_speed", dk.HEALTH_SPEED),
                              ("collider_penetration", dk.HEALTH_COLLIDER_DEPTH)):
            best[measure][live] = np.fmax(best[measure][live], m[live, slot])
        # sustained: a one-frame spike (a grasp, a strain-limit correction) is not jitter
        oscillation = m[:, dk.HEALTH_OSCILLATION]
        sustained = np.minimum(oscillation, self._last_oscillation)
        self._last_oscillation[live] = oscillation[live]
        best["oscillation"][live] = np.fmax(best["oscillation"][live], sustained[live])
        driven_z = m[:, dk.HEALTH_DRIVEN_Z]
        driven = live & (driven_z > -dk.NON_FINITE)
        first = driven & ~(self._driver_z0 > -dk.NON_FINITE)  # the first frame with held particles
        self._driver_z0[first] = driven_z[first]
        self._rise[driven] = np.fmax(self._rise[driven], driven_z[driven] - self._driver_z0[driven])
        self._driver_speed[driven] = np.fmax(self._driver_speed[driven], m[driven, dk.HEALTH_DRIVEN_SPEED])
        if colliders_now is not None:
            for world in np.flatnonzero(live).tolist():
                for before, now in zip(self._collider_z0[world], colliders_now[world], strict=True):
                    self._collider_rise[world] = max(self._collider_rise[world], now[2] - before[2])
                for before, now in zip(self._collider_last[world], colliders_now[world], strict=True):
                    self._collider_speed[world] = max(self._collider_speed[world],
                                                      float(np.linalg.norm(now - before)) / frame_time)
        gain = m[:, dk.HEALTH_ENERGY] - self._start[:, dk.HEALTH_ENERGY]
        best["energy_gain"][live] = np.fmax(best["energy_gain"][live], gain[live])
        self._budget[live] = self._energy_budgets()[live]
        for world in np.flatnonzero(live & self._over_a_bound()).tolist():
            self._check(world)
        self._collider_last = colliders_now if colliders_now is not None else self._collider_z0
        self._time = sim.time

    def _over_a_bound(self) -> np.ndarray:
        """Per world, whether a running measure is above its bound now (NaN is not above: as ``_check``)."""
        bounds = self.bounds()
        over = self._max["energy_gain"] > self._budget
        for measure in ("max_strain", "oscillation", "collider_penetration"):
            if bounds[measure] is not None:
                over |= self._max[measure] > bounds[measure]
        return over

    def _kinetic(self, measures: np.ndarray) -> np.ndarray:
        """Per world, the kinetic energy of the run's start [J] (the energy slot less its gravity part)."""
        x = self.sim.positions().astype(np.float64).reshape(self.sim.world_count, -1, 3)
        mass = self._mass.reshape(self.sim.world_count, -1)
        g = np.asarray(self.sim.scene.gravity, dtype=np.float64)
        return measures[:, dk.HEALTH_ENERGY] + (mass * (x @ g)).sum(axis=1)

    def _energy_budgets(self) -> np.ndarray:
        """Per world, the energy [J] gravity, wind and the drivers may have added so far, plus the tolerance."""
        mass, g = self.world_mass, self.gravity
        speed = self._driver_speed + self._wind + self._collider_speed
        tolerance = self.energy_tolerance * mass * max(g, 1.0) * self.world_size
        return mass * (g * (np.maximum(self._rise, 0.0) + np.maximum(self._collider_rise, 0.0)) + 2.0 * speed ** 2) \
            + tolerance + INITIAL_ENERGY_FACTOR * np.maximum(self._initial, 0.0)

    def bounds(self) -> dict:
        """Measure -> the bound above which it is a violation (None: not bounded in this run)."""
        sim = self.sim
        tau = sim.solver.strain_limit
        thickness = sim.contacts.thickness
        return {
            "max_strain": None if tau is None else (1.0 + self.strain_tolerance) * tau,
            "oscillation": self.max_oscillation,
            "collider_penetration": self.penetration_tolerance * sim.model.thickness,
            "self_penetration": self.penetration_tolerance * thickness if sim.contacts.self_collision else None,
        }

    def _check(self, world: int, measures=("max_strain", "oscillation", "energy_gain", "collider_penetration")):
        bounds = self.bounds()
        for measure in measures:
            if measure == "energy_gain":
                value, bound = self._max["energy_gain"][world], self._budget[world]
            elif measure == "self_penetration":
                value, bound = self._self_penetration(world), bounds[measure]
            else:
                value, bound = self._max[measure][world], bounds[measure]
            if bound is None or value is None or not value > bound:
                continue
            self._violate(world, measure, float(value), float(bound))
            if world in self.sim.failed:
                return

    def _violate(self, world: int, measure: str, value: float, bound: float) -> None:
        sim = self.sim
        if (world, measure) in self._warned:
            return
        self._warned.add((world, measure))
        unit = {"max_strain": "", "oscillation": " m/s", "energy_gain": " J"}.get(measure, " m")
        message = (f"world {world}: {measure} = {value:.4g}{unit} is above its bound {bound:.4g}{unit} at step "
                   f"{sim.steps} (t = {sim.time:.6g} s, dt = {sim.dt:g} s, {sim.solver.integrator}); "
                   f"{_ADVICE[measure]}{_COLLIDER_ADVICE.get(measure, '') if sim.model.colliders is not None else ''}")
        self._violations[world].append({"measure": measure, "value": value, "bound": bound, "step": sim.steps})
        if self.on_violation == "raise":
            raise HealthViolation(message, world=world, measure=measure, value=value, bound=bound, step=sim.steps)
        if self.on_violation == "freeze":
            freeze_world(sim, world, message)
            self._frozen_at[world] = sim.steps
        else:
            warnings.warn(message, HealthWarning, stacklevel=4)

    def finish(self) -> None:
        """End a run: the self-penetration check on the final state (self-collision only)."""
        if self.sim.contacts.self_collision:
            for world in range(self.sim.world_count):
                if world not in self.sim.failed:
                    self._check(world, ("self_penetration",))

    def _self_penetration(self, world: int) -> float:
        cached = getattr(self, "_self_cache", {})
        if (world, self.sim.steps) in cached:
            return cached[(world, self.sim.steps)]
        contacts = self.sim.contacts
        x = self.sim.positions(world).astype(np.float64)
        rows = self.sim._world_rows(world)
        rest = self.sim.model.rest_positions[rows].astype(np.float64)
        i, j = close_pairs(x, contacts.thickness)
        depth = 0.0
        kept = np.linalg.norm(rest[i] - rest[j], axis=1) >= contacts.exclusion
        if np.any(kept):
            depth = float(contacts.thickness - np.linalg.norm(x[i[kept]] - x[j[kept]], axis=1).min())
        self._self_cache = {(world, self.sim.steps): depth}
        return depth

    def report(self, world: int) -> dict:
        """World ``world``'s health in the last run (the ``health`` entry of its metrics)."""
        if not hasattr(self, "_max"):
            return {}
        bounds = self.bounds()
        steps_end = self._frozen_at.get(world, self.sim.steps)
        out = {key: float(values[world]) for key, values in self._max.items()}
        out["self_penetration"] = self._self_penetration(world) if self.sim.contacts.self_collision else None
        out["energy_budget"] = float(self._budget[world])
        out["steps"] = int(steps_end - self._run_start_step)
        out["bounds"] = {**bounds, "energy_gain": out["energy_budget"]}
        out["violations"] = list(self._violations[world])
        out["ok"] = not out["violations"] and world not in self.sim.failed
        for key in ("max_strain", "max_speed", "oscillation", "energy_gain"):
            if not math.isfinite(out[key]) or abs(out[key]) >= dk.NON_FINITE:
                out[key] = math.inf
        return out
