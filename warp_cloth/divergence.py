"""Divergence: find the worlds of a Simulator whose state went non-finite or ran away, then raise
SimulationDiverged or (``on_divergence="freeze"``) stop those worlds and let the others go on.

Freezing writes only the run's state: the States' positions and velocities, and the Control's
inverse masses and pin velocities; the Model is never written.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import SimulationDiverged
from .kernels import diagnostics

__all__ = ["check_divergence", "freeze_world"]


def check_divergence(sim) -> None:
    """Raise SimulationDiverged if any particle of ``sim`` is non-finite or running away (one readback).

    With ``sim.on_divergence == "freeze"`` each bad world is frozen and recorded in ``sim.failed`` instead.
    """
    sim._extremes.zero_()
    state = sim._states[0]
    wp.launch(diagnostics.measure_state_extremes, dim=sim.model.particle_count,
              inputs=[state.x, state.v], outputs=[sim._extremes], device=sim.device)
    distance, speed = sim._extremes.numpy()
    if distance <= sim.max_distance and speed <= sim.max_speed:
        return
    x, v = sim.positions(), sim.velocities()
    with np.errstate(invalid="ignore", over="ignore"):
        badness = np.linalg.norm(v, axis=1) / sim.max_speed + np.linalg.norm(x, axis=1) / sim.max_distance
    badness = np.where(np.isfinite(badness), badness, np.inf)
    estimate = sim.stability.dt
    suggested = min(0.5 * sim.dt, 0.5 * estimate) if estimate > 0 else 0.5 * sim.dt
    bad_worlds = np.unique(sim.model.world_of(np.flatnonzero(badness > 1.0)))
    messages = {}
    for world in bad_worlds.tolist():
        rows = sim._world_rows(world)
        worst = rows.start + int(np.argmax(badness[rows]))
        with np.errstate(invalid="ignore", over="ignore"):
            speed, distance = float(np.linalg.norm(v[worst])), float(np.linalg.norm(x[worst]))
        what = "non-finite" if not np.all(np.isfinite(x[worst])) or not np.all(np.isfinite(v[worst])) \
            else f"running away (|v| = {speed:.3g} m/s, |x| = {distance:.3g} m)"
        where = f" in world {world}" if sim.world_count > 1 else ""
        messages[world] = (worst, (
            f"simulation diverged at step {sim.steps} (t = {sim.time:.6g} s): particle {worst}{where} is "
            f"{what}. The step dt = {sim.dt:g} s is too large or the scene is unstable; the stability estimate "
            f"for {sim.solver.integrator} on this model is {estimate:.3g} s ({sim.stability.note}); "
            f"try dt = {suggested:.3g} s."))
    if sim.on_divergence == "raise":
        worst, message = messages[min(messages)]
        raise SimulationDiverged(message, step=sim.steps, time=sim.time, particle=worst, suggested_dt=suggested)
    for world, (_, message) in messages.items():
        freeze_world(sim, world, message)


def freeze_world(sim, world: int, reason: str) -> None:
    """Stop a failed world: its particles pinned at their starting places, still, its grippers idle."""
    sim.failed[world] = reason
    rows = sim._world_rows(world)
    indices = np.arange(rows.start, rows.stop)
    sim._set_inverse_mass(indices, 0.0)
    for buffer in sim._buffers:
        for array, values in ((buffer.x, sim.scenes[world].cloth.positions), (buffer.v, 0.0)):
            current = array.numpy().copy()
            current[rows] = values
            array.assign(current)
    pin_velocity = sim.control.pin_velocity.numpy().copy()
    pin_velocity[rows] = 0.0
    sim.control.pin_velocity.assign(pin_velocity)
