"""Classic fourth-order Runge-Kutta on positions and velocities.

A step is four acceleration passes (``eval_accelerations``, one kernel generic over the spring
topology), each followed by ``advance_rk4_stage`` (accumulate the stage's slopes, form the next
stage's state), and ``finish_rk4``. Ground contact is resolved once, at the end of the step;
pinned particles follow their pin velocity at every stage.
"""

from typing import Any

import warp as wp

from .forces import CsrSprings, LatticeSprings, particle_acceleration, spring_total
from .launch import launch
from .particles import ControlInputs, ParticleModel, end_step, move_pinned

wp.set_module_options({"enable_backward": False})


@wp.kernel
def eval_acceleration(
    # Model:
    springs: Any,
    particles: ParticleModel,
    # State in:
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # Out:
    acceleration: wp.array(dtype=wp.vec3),
):
    """Acceleration [m s^-2] of every particle (0 for pinned ones), one thread per particle."""
    p = wp.tid()
    w = control.inv_mass[p]
    a = wp.vec3(0.0)
    if w != 0.0:
        a = particle_acceleration(particles, control, p, v[p], spring_total(springs, x, v, x[p], v[p], p), w)
    acceleration[p] = a


for _springs in (LatticeSprings, CsrSprings):
    wp.overload(eval_acceleration, {"springs": _springs})


@wp.kernel
def advance_rk4_stage(
    # State in: the step's start, and this stage's velocity and acceleration
    x0: wp.array(dtype=wp.vec3),
    v0: wp.array(dtype=wp.vec3),
    stage_v: wp.array(dtype=wp.vec3),
    stage_a: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In:
    weight: float,
    first: int,
    h: float,
    # Scratch: slope sums (set on the first stage, accumulated after)
    sum_v: wp.array(dtype=wp.vec3),
    sum_a: wp.array(dtype=wp.vec3),
    # Out: the next stage's state x0 + h k (may be the arrays stage_v came from)
    next_x: wp.array(dtype=wp.vec3),
    next_v: wp.array(dtype=wp.vec3),
):
    """Add this stage's slopes (times ``weight``) to the sums and form the next stage's state at ``x0 + h k``."""
    p = wp.tid()
    kv = stage_v[p]
    ka = stage_a[p]
    if first != 0:
        sum_v[p] = kv * weight
        sum_a[p] = ka * weight
    else:
        sum_v[p] = sum_v[p] + kv * weight
        sum_a[p] = sum_a[p] + ka * weight
    if control.inv_mass[p] == 0.0:
        x_pinned, v_pinned = move_pinned(control, p, x0[p], h)
        next_x[p] = x_pinned
        next_v[p] = v_pinned
    else:
        next_x[p] = x0[p] + kv * h
        next_v[p] = v0[p] + ka * h


@wp.kernel
def finish_rk4(
    # Model:
    particles: ParticleModel,
    # State in:
    x0: wp.array(dtype=wp.vec3),
    v0: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In: the slope sums and the last stage's slopes
    sum_v: wp.array(dtype=wp.vec3),
    sum_a: wp.array(dtype=wp.vec3),
    last_v: wp.array(dtype=wp.vec3),
    last_a: wp.array(dtype=wp.vec3),
    dt: float,
    # State out:
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """x1 = x0 + dt/6 (k1 + 2 k2 + 2 k3 + k4) for x and v, then ground contact."""
    p = wp.tid()
    x1, v1 = end_step(particles, control, p, x0[p], x0[p] + (sum_v[p] + last_v[p]) * (dt / 6.0),
                      v0[p] + (sum_a[p] + last_a[p]) * (dt / 6.0), dt)
    x_out[p] = x1
    v_out[p] = v1


def eval_accelerations(springs, particles: ParticleModel, x: wp.array, v: wp.array, control: ControlInputs,
                       acceleration: wp.array, *, record: bool = False):
    """Every particle's acceleration from ``springs`` (``LatticeSprings`` or ``CsrSprings``) at (x, v)."""
    return launch(eval_acceleration, x.shape[0], [springs, particles, x, v, control], [acceleration], x.device,
                  record)


def advance_rk4(x0: wp.array, v0: wp.array, stage_v: wp.array, stage_a: wp.array, control: ControlInputs,
                weight: float, first: int, h: float, sum_v: wp.array, sum_a: wp.array, next_x: wp.array,
                next_v: wp.array, *, record: bool = False):
    """Accumulate one stage's slopes and form the next stage's state (``advance_rk4_stage``)."""
    return launch(advance_rk4_stage, x0.shape[0], [x0, v0, stage_v, stage_a, control, weight, first, h],
                  [sum_v, sum_a, next_x, next_v], x0.device, record)


def finish_rk4_step(particles: ParticleModel, x0: wp.array, v0: wp.array, control: ControlInputs,
                    sum_v: wp.array, sum_a: wp.array, last_v: wp.array, last_a: wp.array, dt: float,
                    x_out: wp.array, v_out: wp.array, *, record: bool = False):
    """The step's end state from the slope sums, then ground contact (``finish_rk4``)."""
    return launch(finish_rk4, x0.shape[0], [particles, x0, v0, control, sum_v, sum_a, last_v, last_a, dt],
                  [x_out, v_out], x0.device, record)
