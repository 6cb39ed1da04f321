"""The pickers' per-frame work on the device (kernels/pickers.py through envs.picker.Pickers) against the numpy
code it replaced, written out here: the nearest particle (norm, argmin's tie rule, held particles skipped,
NaN and frozen worlds), pin velocities written only for held particles, inverse masses kept in step with
the Simulator's host copy."""

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth.envs.garments import build
from warp_cloth.envs.picker import Pickers
from warp_cloth.envs.tasks import Task
from warp_cloth.kernels import pickers as kernels
from warp_cloth.materials import PRESETS

# The test kernels below call kernels/coverage's and kernels/pickers' functions, which compile into this module
# under its options: no FMA contraction, as those modules set, or CUDA's fused multiply-adds change numpy's bits.
wp.set_module_options({"fuse_fp": False})

WORLDS, PICKERS = 5, 3


def _pickers(device):
    cloth = build("towel", 0.2, 0.2, 0.04, PRESETS["cotton"])  # 6 x 6 particles
    sim = wc.Simulator([Task.scene(cloth)] * WORLDS, device=device, integrator="xpbd", dt=1.0 / 240.0,
                       on_divergence="freeze")
    return sim, Pickers(sim, PICKERS, reach=0.05, frame_substeps=4)


def numpy_pick_nearest(held, position, wants, live, x, reach):
    """The numpy pick of the previous Pickers.pick_nearest: picker by picker, others' particles excluded."""
    held = held.copy()
    for k in range(held.shape[1]):
        looking = wants[:, k] & (held[:, k] < 0) & live
        if not looking.any():
            continue
        distance = np.linalg.norm(x[looking] - position[looking, k][:, None, :], axis=2)
        for other in range(held.shape[1]):
            h = held[looking, other]
            mine = h >= 0
            distance[np.flatnonzero(mine), h[mine]] = np.inf
        nearest = np.argmin(distance, axis=1)
        close = distance[np.arange(len(nearest)), nearest] <= reach
        held[np.flatnonzero(looking)[close], k] = nearest[close]
    return held


def test_pick_nearest_is_the_numpy_pick(device):
    sim, pickers = _pickers(device)
    n = sim.world_particles
    rng = np.random.default_rng(2)
    x = sim.positions().reshape(WORLDS, n, 3).astype(np.float64)
    x[:, 7] = x[:, 8]  # two particles in one place: a tie argmin settles by the lower index
    x[3, 4] = np.nan  # a NaN distance: numpy's argmin takes it and it is never within reach
    sim.state.x.assign(x.reshape(-1, 3).astype(np.float32))
    x32 = sim.positions().reshape(WORLDS, n, 3)
    pickers.position = x32[:, [7, 0, 20]].astype(np.float64) + rng.normal(scale=0.01, size=(WORLDS, PICKERS, 3))
    pickers.position[:, 0] = x32[:, 8]  # exactly on the tied pair
    pickers.position[2, 1] += 1.0  # out of reach
    pickers.held[1, 2] = 7  # held already: not taken again, and picker 2 of world 1 does not look
    sim._set_inverse_mass(np.array([n + 7]), 0.0)
    sim.failed[4] = "frozen for the test"  # a frozen world picks nothing
    wants = np.ones((WORLDS, PICKERS), dtype=bool)
    wants[0, 2] = False
    want = numpy_pick_nearest(pickers.held, pickers.position, wants, np.arange(WORLDS) != 4, x32, pickers.reach)
    pickers.pick_nearest(wants)
    assert pickers.held.tolist() == want.tolist()
    assert pickers.held[0, 0] == 7 and pickers.held[1, 0] == 8  # the tie; 7 is held in world 1
    assert (pickers.held[3] < 0).all() and (pickers.held[4] < 0).all() and pickers.held[2, 1] < 0  # NaN, frozen, far
    # the device's inverse masses are the host copy: zero exactly for the held particles of running worlds
    inv = sim.control.inv_mass.numpy()
    assert inv.tobytes() == sim._inv_mass_host.tobytes()
    rows = np.arange(WORLDS)[:, None] * n + pickers.held
    assert set(np.flatnonzero(inv == 0.0)) == set(rows[pickers.held >= 0].tolist())


def test_carry_writes_only_the_held_particles(device):
    sim, pickers = _pickers(device)
    n = sim.world_particles
    before = np.random.default_rng(0).normal(size=(WORLDS * n, 3)).astype(np.float32)
    sim.control.pin_velocity.assign(before)
    pickers.hold([0, 0, 2, 4], [0, 2, 1, 0], [3, 9, 3, 5])
    sim.failed[4] = "frozen"  # its particles keep their pin velocity
    velocity = np.random.default_rng(1).normal(size=(WORLDS, PICKERS, 3))
    pickers.carry(velocity)
    want = before.copy()
    for w, k, p in ((0, 0, 3), (0, 2, 9), (2, 1, 3)):
        want[w * n + p] = velocity[w, k]
    assert sim.control.pin_velocity.numpy().tobytes() == want.tobytes()
    pickers.stop()
    for w, p in ((0, 3), (0, 9), (2, 3)):
        want[w * n + p] = 0.0
    assert sim.control.pin_velocity.numpy().tobytes() == want.tobytes()
    pickers.release(np.ones((WORLDS, PICKERS), dtype=bool))  # world 4 is frozen: its particle stays pinned
    inv = sim.control.inv_mass.numpy()
    assert inv.tobytes() == sim._inv_mass_host.tobytes()
    assert np.flatnonzero(inv == 0.0).tolist() == [4 * n + 5]


@pytest.mark.parametrize("steps", [3])
def test_a_picker_episode_carries_what_it_picks(device, steps):
    """End to end: a picker aimed at a corner picks it and carries it up by the commanded height."""
    env = wc.envs.make("ClothFold", 2, device=device, width=0.2, height=0.2, spacing=0.04, seed=0)
    env.reset(seed=0)
    corner = env.sim.positions().reshape(2, -1, 3)[:, 0].astype(np.float64)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[:, 0, :3] = corner + [0.0, 0.0, 0.05]
    action[:, 0, 3] = 1.0
    action[:, 1, :3] = env.pickers.position[:, 1]
    env.pickers.position[:, 0] = corner  # the picker starts on the corner
    for _ in range(steps):
        env.step(action)
    assert (env.pickers.held[:, 0] == 0).all()
    lifted = env.sim.positions().reshape(2, -1, 3)[:, 0]
    assert np.allclose(lifted, corner + [0.0, 0.0, 0.05], atol=2e-3)
    env.close()


@wp.kernel
def _distances(x: wp.array(dtype=wp.vec3), picker: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    out[i] = kernels.picker_distance(x[i], picker[i])


def test_the_distance_is_numpys_norm_bitwise(device):
    rng = np.random.default_rng(8)
    x = rng.normal(scale=0.3, size=(20000, 3)).astype(np.float32)
    picker = rng.normal(scale=0.3, size=(20000, 3))
    out = wp.zeros(len(x), dtype=wp.float64, device=device)
    inputs = [wp.array(x, dtype=wp.vec3, device=device), wp.array(picker, dtype=wp.vec3d, device=device)]
    wp.launch(_distances, len(x), inputs=inputs, outputs=[out], device=device)
    assert out.numpy().tobytes() == np.linalg.norm(x - picker, axis=1).tobytes()
