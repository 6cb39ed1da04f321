"""The environments' action modes: what one ``step``'s action does to every world's pickers.

"picker", after SoftGym's ``PickerPickPlace.step`` (softgym/action_space/action_space.py): each
picker's action is ``[x, y, z, pick]`` [m, m, m, -]; a picker whose ``pick <= 0.5`` lets go first,
then every picker moves in a straight line to (x, y, z), and one with ``pick > 0.5`` that holds
nothing takes the nearest particle within reach at the start of each frame, carrying it by its own
displacement (``Picker.step``). SoftGym moves 0.01 m per FleX step and so takes a varying number of
steps; here every action lasts ``PICKER_FRAMES`` frames so all worlds stay in step and independent.

"pick_place", a primitive after SoftGym's ``PickerQPG.step`` (same file) in world coordinates:
each picker's action is ``[pick_x, pick_y, place_x, place_y]`` [m]; the picker takes the highest
particle within reach of the vertical line through the pick point (what a top-down camera sees;
none there: it stays idle), lifts it by ``lift_height``, carries it over the place point, lowers it
to the height it was taken from, lets go and the cloth settles (SoftGym: 20 steps).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ACTIONS", "PICKER_FRAMES", "PICK_PLACE_FRAMES", "act"]

PICKER_FRAMES = 10
PICK_PLACE_FRAMES = {"lift": 6, "carry": 18, "lower": 6, "settle": 20}
"""Frames (of FRAME_TIME) of each phase of a pick_place action."""


def _picker(env, actions: np.ndarray) -> None:
    pickers = env.pickers
    wants = actions[..., 3] > 0.5
    pickers.release(~wants)
    pickers.move(actions[..., :3], PICKER_FRAMES, wants=wants)


def _highest_under(x: np.ndarray, point: np.ndarray, reach: float, taken) -> int:
    """World-local index of the highest particle within ``reach`` [m] of the vertical line through ``point`` (2,)."""
    horizontal = np.linalg.norm(x[:, :2] - point, axis=1)
    candidates = np.flatnonzero(horizontal <= reach)
    candidates = candidates[~np.isin(candidates, list(taken))]
    if candidates.size == 0:
        return -1
    return int(candidates[np.argmax(x[candidates, 2])])


def _pick_place(env, actions: np.ndarray) -> None:
    pickers, sim = env.pickers, env.sim
    n = sim.world_particles
    everyone = np.ones(pickers.held.shape, dtype=bool)
    pickers.release(everyone)
    x = sim.positions().astype(np.float64)
    picked_height = np.zeros((env.num_envs, pickers.count))
    for world in range(env.num_envs):
        if world in sim.failed:
            continue
        local = x[world * n:(world + 1) * n]
        for k in range(pickers.count):
            taken = pickers.held[world][pickers.held[world] >= 0]
            particle = _highest_under(local, actions[world, k, :2], pickers.reach, taken)
            if particle >= 0:
                pickers.held[world, k] = particle  # the masses are set below, for every world at once
                pickers.position[world, k] = local[particle]
                picked_height[world, k] = local[particle, 2]
            else:  # idle: it stays where the pick point is, on the floor
                pickers.position[world, k] = [*actions[world, k, :2], 0.0]
    idle = pickers.held < 0
    worlds, which = np.nonzero(~idle)
    particles = pickers.held[worlds, which]
    pickers.held[worlds, which] = -1
    pickers.hold(worlds, which, particles)
    lift = env.task.lift_height
    up = pickers.position.copy()
    up[..., 2] += lift
    over = up.copy()
    over[..., :2] = actions[..., 2:4]
    down = over.copy()
    down[..., 2] = picked_height
    for target in (up, over, down):
        target[idle] = pickers.position[idle]
    pickers.move(up, PICK_PLACE_FRAMES["lift"])
    pickers.move(over, PICK_PLACE_FRAMES["carry"])
    pickers.move(down, PICK_PLACE_FRAMES["lower"])
    pickers.release(everyone)
    pickers.settle(PICK_PLACE_FRAMES["settle"])


ACTIONS = {"picker": _picker, "pick_place": _pick_place}
"""Action modes by name."""


def act(env, actions: np.ndarray) -> None:
    """Apply one step's actions (num_envs, P, 4), already clipped to the action space."""
    ACTIONS[env.action_mode](env, actions)
