"""Classic fourth-order Runge-Kutta on positions and velocities.

A step is four acceleration passes, each followed by ``rk4_stage`` (accumulate the stage's slopes,
form the next stage's state), and ``rk4_finish``. Ground contact is resolved once, at the end of
the step; pinned particles follow their pin velocity at every stage.
"""

import warp as wp

from .forces import CsrSprings, LatticeSprings, csr_spring_total, lattice_spring_total, particle_acceleration
from .particles import ControlInputs, ParticleModel, apply_ground, move_pinned

wp.set_module_options({"enable_backward": False})


@wp.kernel
def eval_acceleration_lattice(
    # Model
    springs: LatticeSprings,
    particles: ParticleModel,
    # Control
    control: ControlInputs,
    # State in
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    # Out
    acceleration: wp.array(dtype=wp.vec3),
):
    """Acceleration [m s^-2] of every particle (0 for pinned ones) on a regular lattice."""
    p = wp.tid()
    w = particles.inv_mass[p]
    a = wp.vec3(0.0)
    if w != 0.0:
        a = particle_acceleration(particles, control, p, v[p], lattice_spring_total(springs, x, v, x[p], v[p], p), w)
    acceleration[p] = a


@wp.kernel
def eval_acceleration_csr(
    # Model
    springs: CsrSprings,
    particles: ParticleModel,
    # Control
    control: ControlInputs,
    # State in
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    # Out
    acceleration: wp.array(dtype=wp.vec3),
):
    """Acceleration [m s^-2] of every particle (0 for pinned ones), any topology."""
    p = wp.tid()
    w = particles.inv_mass[p]
    a = wp.vec3(0.0)
    if w != 0.0:
        a = particle_acceleration(particles, control, p, v[p], csr_spring_total(springs, x, v, x[p], v[p], p), w)
    acceleration[p] = a


@wp.kernel
def rk4_stage(
    # Model
    particles: ParticleModel,
    # Control
    control: ControlInputs,
    # State in: the step's start, and this stage's velocity and acceleration
    x0: wp.array(dtype=wp.vec3),
    v0: wp.array(dtype=wp.vec3),
    stage_v: wp.array(dtype=wp.vec3),
    stage_a: wp.array(dtype=wp.vec3),
    weight: float,
    first: int,
    h: float,
    # Out: slope sums, and the next stage's state x0 + h k (may alias stage_v)
    sum_v: wp.array(dtype=wp.vec3),
    sum_a: wp.array(dtype=wp.vec3),
    next_x: wp.array(dtype=wp.vec3),
    next_v: wp.array(dtype=wp.vec3),
):
    p = wp.tid()
    kv = stage_v[p]
    ka = stage_a[p]
    if first != 0:
        sum_v[p] = kv * weight
        sum_a[p] = ka * weight
    else:
        sum_v[p] = sum_v[p] + kv * weight
        sum_a[p] = sum_a[p] + ka * weight
    if particles.inv_mass[p] == 0.0:
        x_pinned, v_pinned = move_pinned(control, p, x0[p], h)
        next_x[p] = x_pinned
        next_v[p] = v_pinned
    else:
        next_x[p] = x0[p] + kv * h
        next_v[p] = v0[p] + ka * h


@wp.kernel
def rk4_finish(
    # Model
    particles: ParticleModel,
    # Control
    control: ControlInputs,
    # State in
    x0: wp.array(dtype=wp.vec3),
    v0: wp.array(dtype=wp.vec3),
    sum_v: wp.array(dtype=wp.vec3),
    sum_a: wp.array(dtype=wp.vec3),
    last_v: wp.array(dtype=wp.vec3),
    last_a: wp.array(dtype=wp.vec3),
    dt: float,
    # State out
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """x1 = x0 + dt/6 (k1 + 2 k2 + 2 k3 + k4) for x and v, then ground contact."""
    p = wp.tid()
    x1 = wp.vec3(0.0)
    v1 = wp.vec3(0.0)
    if particles.inv_mass[p] == 0.0:
        x1, v1 = move_pinned(control, p, x0[p], dt)
    else:
        x1 = x0[p] + (sum_v[p] + last_v[p]) * (dt / 6.0)
        v1 = v0[p] + (sum_a[p] + last_a[p]) * (dt / 6.0)
        x1, v1 = apply_ground(particles, x1, v1)
    x_out[p] = x1
    v_out[p] = v1
