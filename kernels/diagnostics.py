"""Cheap whole-state checks, run once per frame: is anything non-finite or running away, and the
per-world health measures (strain, speed, oscillation, energy, penetration) that warp_cloth/health.py reads."""

import warp as wp

from .colliders import Colliders, collider_distance
from .launch import launch

# Forward simulation only: no adjoint code, which halves compile time.
wp.set_module_options({"enable_backward": False})

# Stand-in magnitude for a non-finite value, so that atomic_max sees it.
NON_FINITE = 1.0e30

# Slots of one world's row in the health measures (HEALTH_SLOTS floats per world).
HEALTH_SPEED, HEALTH_OSCILLATION, HEALTH_ENERGY, HEALTH_STRAIN = 0, 1, 2, 3
HEALTH_DRIVEN_Z, HEALTH_DRIVEN_SPEED, HEALTH_COLLIDER_DEPTH, HEALTH_ELASTIC = 4, 5, 6, 7
HEALTH_SLOTS = 8


@wp.func
def finite_or_big(value: float):
    """``value``, or NON_FINITE where it is non-finite or larger (NaN fails every comparison)."""
    if not (value <= NON_FINITE):
        return NON_FINITE
    return value


@wp.kernel
def measure_particle_health(
    # Model:
    model_inv_mass: wp.array(dtype=float),
    gravity: wp.vec3,
    world_particles: int,
    # State in:
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    x_frame_start: wp.array(dtype=wp.vec3),
    frame_time: float,
    # Out: HEALTH_SLOTS per world, reset by the caller (to 0, the driven z slot to -NON_FINITE)
    health: wp.array(dtype=float),
):
    """Per world: max |v|, max oscillation (|v| - |x - x_frame_start| / frame_time over free particles),
    kinetic plus gravitational energy of the particles with mass (sum), and of the held or driven
    particles (inverse mass 0 in the Control) the highest z and the largest frame speed."""
    p = wp.tid()
    row = (p / world_particles) * HEALTH_SLOTS
    vp = v[p]
    speed = finite_or_big(wp.length(vp))
    wp.atomic_max(health, row + HEALTH_SPEED, speed)
    travel = wp.length(x[p] - x_frame_start[p]) / frame_time
    if inv_mass[p] > 0.0:
        wp.atomic_max(health, row + HEALTH_OSCILLATION, finite_or_big(speed - travel))
    else:
        wp.atomic_max(health, row + HEALTH_DRIVEN_SPEED, finite_or_big(travel))
        wp.atomic_max(health, row + HEALTH_DRIVEN_Z, finite_or_big(x[p][2]))
    if model_inv_mass[p] > 0.0:
        energy = (0.5 * wp.dot(vp, vp) - wp.dot(gravity, x[p])) / model_inv_mass[p]
        wp.atomic_add(health, row + HEALTH_ENERGY, wp.clamp(energy, -NON_FINITE, NON_FINITE))


@wp.kernel
def measure_spring_health(
    # Model:
    pairs: wp.array(dtype=wp.vec2i),
    rest_length: wp.array(dtype=float),
    stiffness: wp.array(dtype=float),
    limited: wp.array(dtype=int),
    world_particles: int,
    # State in:
    x: wp.array(dtype=wp.vec3),
    # Control:
    inv_mass: wp.array(dtype=float),
    # Out: HEALTH_SLOTS per world (as measure_particle_health)
    health: wp.array(dtype=float),
):
    """Per world: elastic energy 0.5 k (l - l0)^2 summed over every spring, and the largest stretch
    l / l0 - 1 over the springs marked in ``limited`` (structural, shear, stitch: the limiter's) that
    have a free end (the limiter cannot shorten a spring whose both ends are held or driven)."""
    s = wp.tid()
    i = pairs[s][0]
    j = pairs[s][1]
    row = (i / world_particles) * HEALTH_SLOTS
    length = wp.length(x[j] - x[i])
    stretch = length - rest_length[s]
    wp.atomic_add(health, row + HEALTH_ELASTIC, wp.min(0.5 * stiffness[s] * stretch * stretch, NON_FINITE))
    free = inv_mass[i] > 0.0 or inv_mass[j] > 0.0
    if limited[s] == 1 and rest_length[s] > 0.0 and free:
        wp.atomic_max(health, row + HEALTH_STRAIN, finite_or_big(stretch / rest_length[s]))


@wp.kernel
def measure_collider_depth(
    # Model:
    colliders: Colliders,
    # State in:
    x: wp.array(dtype=wp.vec3),
    pose: wp.array(dtype=wp.transform),
    # Out: HEALTH_SLOTS per world (as measure_particle_health)
    health: wp.array(dtype=float),
):
    """Per world: the deepest any particle lies inside one of its world's colliders [m] (0 if none)."""
    p = wp.tid()
    world = p / colliders.world_particles
    deepest = float(0.0)
    for c in range(colliders.world_start[world], colliders.world_start[world + 1]):
        local = wp.transform_point(wp.transform_inverse(pose[c]), x[p])
        distance, _normal = collider_distance(colliders, c, local)
        deepest = wp.max(deepest, -distance)
    wp.atomic_max(health, world * HEALTH_SLOTS + HEALTH_COLLIDER_DEPTH, finite_or_big(deepest))


@wp.kernel
def measure_state_extremes(
    # State in:
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    # Out: [max |x| m, max |v| m/s], reset to 0 by the caller
    extremes: wp.array(dtype=float),
):
    """Fold each particle's |x| and |v| (non-finite ones as NON_FINITE) into ``extremes`` by atomic max."""
    i = wp.tid()
    position = wp.length(x[i])
    speed = wp.length(v[i])
    # NaN fails every comparison, so "not <=" catches it.
    if not (position <= NON_FINITE):
        position = NON_FINITE
    if not (speed <= NON_FINITE):
        speed = NON_FINITE
    wp.atomic_max(extremes, 0, position)
    wp.atomic_max(extremes, 1, speed)


def measure_extremes(x: wp.array, v: wp.array, extremes: wp.array, *, record: bool = False):
    """Fold max |x| and max |v| into ``extremes`` (zeroed by the caller) (``measure_state_extremes``)."""
    return launch(measure_state_extremes, x.shape[0], [x, v], [extremes], x.device, record)
