"""Provot (1995) strain limiting: shorten over-stretched springs, then fix velocities.

Springs are processed colour by colour (no two springs of one colour share a particle), so each
launch updates positions without races and the result is a true Gauss-Seidel sweep, identical on
CPU and GPU. On the CPU one single-thread launch runs the whole pass in the same order.
"""

import warp as wp

from .launch import launch
from .particles import ParticleModel, apply_ground

# Forward simulation only: no adjoint code, which halves compile time.
wp.set_module_options({"enable_backward": False})


@wp.func
def shorten_spring(
    spring_indices: wp.array(dtype=wp.vec2i),
    spring_rest_length: wp.array(dtype=float),
    inv_mass: wp.array(dtype=float),
    max_stretch: float,
    s: int,
    x: wp.array(dtype=wp.vec3),
):
    """Shorten spring s to at most ``max_stretch * rest_length``, the move shared by inverse mass."""
    ij = spring_indices[s]
    i = ij[0]
    j = ij[1]
    wi = inv_mass[i]
    wj = inv_mass[j]
    w_sum = wi + wj
    if w_sum == 0.0:
        return
    d = x[j] - x[i]
    length = wp.length(d)
    limit = max_stretch * spring_rest_length[s]
    if length <= limit:
        return
    correction = d * ((length - limit) / (length * w_sum))
    x[i] = x[i] + correction * wi
    x[j] = x[j] - correction * wj


@wp.func
def correct_velocity(
    particles: ParticleModel,
    inv_mass: wp.array(dtype=float),
    x_predicted: wp.array(dtype=wp.vec3),
    inv_dt: float,
    i: int,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """``v += (x - x_predicted) / dt`` for a free particle, then ground contact again."""
    if inv_mass[i] == 0.0:
        return
    x1 = x[i]
    v1 = v[i] + (x1 - x_predicted[i]) * inv_dt
    x1, v1 = apply_ground(particles, x1, v1)
    x[i] = x1
    v[i] = v1


@wp.kernel
def limit_strain_color(
    # Model:
    spring_indices: wp.array(dtype=wp.vec2i),
    spring_rest_length: wp.array(dtype=float),
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    max_stretch: float,
    color_start: int,
    # State out: positions, shortened in place
    x: wp.array(dtype=wp.vec3),
):
    """One colour of springs in parallel (launch with the colour's spring count)."""
    shorten_spring(spring_indices, spring_rest_length, inv_mass, max_stretch, color_start + wp.tid(), x)


@wp.func
def limit_strain_pass(
    spring_indices: wp.array(dtype=wp.vec2i),
    spring_rest_length: wp.array(dtype=float),
    particles: ParticleModel,
    inv_mass: wp.array(dtype=float),
    max_stretch: float,
    spring_count: int,
    iterations: int,
    inv_dt: float,
    x_predicted: wp.array(dtype=wp.vec3),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """``limit_strain_serial``'s pass in the calling thread (also run by ``kernels.fused_step``).

    The same arithmetic in the same order as ``copy_positions``, the coloured launches and
    ``apply_position_correction``, in one launch instead of one per colour and sweep.
    """
    particle_count = x.shape[0]
    for i in range(particle_count):
        x_predicted[i] = x[i]
    for _iteration in range(iterations):
        # A while loop, not range(): Warp's range() carries a step of either sign, whose tests cost
        # this hot loop about a third of its time on the CPU.
        s = int(0)
        while s < spring_count:
            shorten_spring(spring_indices, spring_rest_length, inv_mass, max_stretch, s, x)
            s += 1
    for i in range(particle_count):
        correct_velocity(particles, inv_mass, x_predicted, inv_dt, i, x, v)


@wp.kernel
def limit_strain_serial(
    # Model:
    spring_indices: wp.array(dtype=wp.vec2i),
    spring_rest_length: wp.array(dtype=float),
    particles: ParticleModel,
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    max_stretch: float,
    spring_count: int,
    iterations: int,
    inv_dt: float,
    # Scratch:
    x_predicted: wp.array(dtype=wp.vec3),
    # State out: positions and velocities, corrected in place
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """The whole strain-limit pass in one thread (launch dim 1), the CPU path: ``limit_strain_pass``."""
    limit_strain_pass(spring_indices, spring_rest_length, particles, inv_mass, max_stretch, spring_count, iterations,
                      inv_dt, x_predicted, x, v)


@wp.kernel
def apply_position_correction(
    # Model:
    particles: ParticleModel,
    # Control:
    inv_mass: wp.array(dtype=float),
    # In: the positions before the correction
    x_predicted: wp.array(dtype=wp.vec3),
    inv_dt: float,
    # State out: velocities follow the corrected positions
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """Velocities follow the strain-limit correction: ``v += (x - x_predicted) / dt``; contact again."""
    correct_velocity(particles, inv_mass, x_predicted, inv_dt, wp.tid(), x, v)


@wp.kernel
def copy_positions(
    # State in:
    source: wp.array(dtype=wp.vec3),
    # Out:
    target: wp.array(dtype=wp.vec3),
):
    """target = source, element by element."""
    i = wp.tid()
    target[i] = source[i]


def save_positions(source: wp.array, target: wp.array, *, record: bool = False):
    """Copy particle positions (``copy_positions``)."""
    return launch(copy_positions, source.shape[0], [source], [target], source.device, record)


def limit_strain(spring_indices: wp.array, spring_rest_length: wp.array, inv_mass: wp.array, max_stretch: float,
                 begin: int, end: int, x: wp.array, *, record: bool = False):
    """Shorten the springs ``begin:end`` (one colour: no two share a particle) in parallel."""
    return launch(limit_strain_color, end - begin, [spring_indices, spring_rest_length, inv_mass, max_stretch, begin],
                  [x], x.device, record)


def limit_strain_in_order(spring_indices: wp.array, spring_rest_length: wp.array, particles: ParticleModel,
                          inv_mass: wp.array, max_stretch: float, spring_count: int, iterations: int, dt: float,
                          x_predicted: wp.array, x: wp.array, v: wp.array, *, record: bool = False):
    """The whole pass, every sweep and the velocity correction, in one thread (``limit_strain_serial``)."""
    return launch(limit_strain_serial, min(spring_count, 1),
                  [spring_indices, spring_rest_length, particles, inv_mass, max_stretch, spring_count, iterations,
                   1.0 / dt, x_predicted], [x, v], x.device, record)


def correct_velocities(particles: ParticleModel, inv_mass: wp.array, x_predicted: wp.array, dt: float, x: wp.array,
                       v: wp.array, *, record: bool = False):
    """``v += (x - x_predicted) / dt`` for free particles, then ground contact (``apply_position_correction``)."""
    return launch(apply_position_correction, x.shape[0], [particles, inv_mass, x_predicted, 1.0 / dt], [x, v],
                  x.device, record)
