"""The pickers' per-frame work on the device, every world in one launch: pin velocities of the held
particles, the nearest particle to a picker, and a scatter of a few inverse masses.

Each replaces a host read-modify-write of a whole (W n) array (warp_cloth.envs.picker): only the held
particles' entries change, as before. The nearest particle repeats numpy's arithmetic (float64
``sqrt((dx^2 + dy^2) + dz^2)``, no fused multiply-add) and ``argmin``'s tie rule (the lowest index of
the smallest distance), so a pick is the one numpy's ``Pickers.pick_nearest`` made.
"""

import warp as wp

from .launch import launch

wp.set_module_options({"enable_backward": False, "fuse_fp": False})

__all__ = ["held_velocities", "held_velocities_launch", "nearest_distance", "nearest_index", "nearest_launch",
           "scatter_floats", "scatter_floats_launch"]

NO_INDEX = 2147483647  # nearest_index's start: no candidate


@wp.kernel
def held_velocities(
    # In:
    held: wp.array2d(dtype=wp.int32),
    velocity: wp.array2d(dtype=wp.vec3),
    particles: int,
    # Out:
    pin_velocity: wp.array(dtype=wp.vec3),
):
    """pin_velocity[w n + held[w, k]] = velocity[w, k] for every picker k of world w holding a particle
    (held >= 0), in picker order (a later picker wins, as numpy's assignment). One thread per world."""
    world = wp.tid()
    for k in range(held.shape[1]):
        p = held[world, k]
        if p >= 0:
            pin_velocity[world * particles + p] = velocity[world, k]


@wp.func
def picker_distance(x: wp.vec3, picker: wp.vec3d) -> wp.float64:
    """np.linalg.norm(x - picker) of a float32 particle and a float64 picker [m]: sqrt((dx^2 + dy^2) + dz^2)."""
    dx = wp.float64(x[0]) - picker[0]
    dy = wp.float64(x[1]) - picker[1]
    dz = wp.float64(x[2]) - picker[2]
    return wp.sqrt((dx * dx + dy * dy) + dz * dz)


@wp.func
def taken(held: wp.array2d(dtype=wp.int32), world: int, particle: int) -> bool:
    result = int(0)
    for k in range(held.shape[1]):
        if held[world, k] == particle:
            result = 1
    return result != 0


@wp.kernel
def nearest_distance(
    # In:
    positions: wp.array(dtype=wp.vec3),
    particles: int,
    looking: wp.array(dtype=wp.int32),
    picker: wp.array(dtype=wp.vec3d),
    held: wp.array2d(dtype=wp.int32),
    # Out:
    best: wp.array(dtype=wp.float64),
    not_a_number: wp.array(dtype=wp.int32),
):
    """best[w] = the smallest distance [m] from world w's picker to a particle no picker of w holds (best
    starts at +inf), for worlds with looking[w] != 0; not_a_number[w] = 1 where a distance is NaN (numpy's
    argmin would pick it, and it is never within reach). One thread per particle of every world."""
    tid = wp.tid()
    world = tid // particles
    if looking[world] == 0:
        return
    i = tid - world * particles
    if taken(held, world, i):
        return
    d = picker_distance(positions[tid], picker[world])
    if wp.isnan(d):
        not_a_number[world] = 1
    else:
        wp.atomic_min(best, world, d)


@wp.kernel
def nearest_index(
    # In:
    positions: wp.array(dtype=wp.vec3),
    particles: int,
    looking: wp.array(dtype=wp.int32),
    picker: wp.array(dtype=wp.vec3d),
    held: wp.array2d(dtype=wp.int32),
    best: wp.array(dtype=wp.float64),
    # Out:
    index: wp.array(dtype=wp.int32),
):
    """index[w] = the lowest world-local index whose distance equals best[w] (argmin's choice; index starts
    at NO_INDEX). One thread per particle of every world."""
    tid = wp.tid()
    world = tid // particles
    if looking[world] == 0:
        return
    i = tid - world * particles
    if taken(held, world, i):
        return
    if picker_distance(positions[tid], picker[world]) == best[world]:
        wp.atomic_min(index, world, i)


@wp.kernel
def scatter_floats(
    # In:
    indices: wp.array(dtype=wp.int32),
    values: wp.array(dtype=float),
    # Out:
    out: wp.array(dtype=float),
):
    """out[indices[i]] = values[i] (a repeated index must carry one value)."""
    i = wp.tid()
    out[indices[i]] = values[i]


def held_velocities_launch(held, velocity, particles: int, pin_velocity):
    """One launch of ``held_velocities`` over held's W worlds."""
    launch(held_velocities, held.shape[0], [held, velocity, particles], [pin_velocity], pin_velocity.device)


def nearest_launch(positions, particles: int, looking, picker, held, best, not_a_number, index):
    """``nearest_distance`` then ``nearest_index`` over every particle (best at +inf, not_a_number at 0 and
    index at NO_INDEX on entry)."""
    device = positions.device
    launch(nearest_distance, positions.shape[0], [positions, particles, looking, picker, held],
           [best, not_a_number], device)
    launch(nearest_index, positions.shape[0], [positions, particles, looking, picker, held, best], [index], device)


def scatter_floats_launch(indices, values, out):
    """One launch of ``scatter_floats`` over ``indices``."""
    launch(scatter_floats, indices.shape[0], [indices, values], [out], out.device)
