"""Backward Euler linearised once per step (Baraff and Witkin 1998), matrix-free.

Solve ``(M - dt D - dt^2 K) dv = dt (f0 + dt K v0)`` for the velocity change dv, with K and D
the spring force Jacobians with respect to position and velocity at the step's start. The
compressive part of K is dropped (``max(0, 1 - l0/|l|)``), which keeps the system symmetric
positive definite, so conjugate gradients apply. Pinned particles are filtered: their rows are
the identity with zero right-hand side, and free rows ignore pinned columns.
"""

import warp as wp

from .forces import CsrSprings, spring_total
from .launch import launch
from .particles import ControlInputs, ParticleModel, end_step
from .springs import guarded_length

wp.set_module_options({"enable_backward": False})


@wp.func
def spring_jacobians(xi: wp.vec3, xj: wp.vec3, rest_length: float, stiffness: float, damping: float):
    """(df_i/dx_j, df_i/dv_j) of one spring, 3x3 each; the compressive term is clamped at zero."""
    l = xj - xi
    length = guarded_length(l)
    d = l * (1.0 / length)
    outer = wp.outer(d, d)
    tangent = wp.max(0.0, 1.0 - rest_length / length)
    identity = wp.identity(n=3, dtype=float)
    k = (outer + (identity - outer) * tangent) * stiffness
    c = outer * damping
    return k, c


@wp.kernel
def implicit_rhs(
    # Model:
    springs: CsrSprings,
    particles: ParticleModel,
    # State in:
    x0: wp.array(dtype=wp.vec3),
    v0: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In:
    dt: float,
    # Out:
    rhs: wp.array(dtype=wp.vec3),
    inv_diagonal: wp.array(dtype=wp.vec3),
):
    """Right-hand side dt (f0 + dt K v0) and the inverse diagonal of the system (Jacobi preconditioner)."""
    p = wp.tid()
    w = control.inv_mass[p]
    if w == 0.0:
        rhs[p] = wp.vec3(0.0)
        inv_diagonal[p] = wp.vec3(1.0)
        return
    xp = x0[p]
    vp = v0[p]
    mass = 1.0 / w
    force = spring_total(springs, x0, v0, xp, vp, p) + particles.gravity * mass
    drag = float(0.0)
    if particles.drag_enabled != 0:
        drag = particles.drag[p]
        force += (control.wind[0] - vp) * drag
    stiffness_times_v = wp.vec3(0.0)
    diagonal = wp.vec3(mass + dt * drag)
    for e in range(springs.offsets[p], springs.offsets[p + 1]):
        j = springs.neighbor[e]
        k, c = spring_jacobians(xp, x0[j], springs.rest_length[e], springs.stiffness[e], springs.damping[e])
        stiffness_times_v += k * (v0[j] - vp)
        block = k * (dt * dt) + c * dt
        diagonal += wp.vec3(block[0, 0], block[1, 1], block[2, 2])
    rhs[p] = (force + stiffness_times_v * dt) * dt
    inv_diagonal[p] = wp.cw_div(wp.vec3(1.0), diagonal)


@wp.func
def system_row(
    springs: CsrSprings,
    particles: ParticleModel,
    control: ControlInputs,
    x0: wp.array(dtype=wp.vec3),
    dt: float,
    u: wp.array(dtype=wp.vec3),
    p: int,
):
    """Row p of (M - dt D - dt^2 K) u; pinned rows are the identity, free rows ignore pinned columns."""
    w = control.inv_mass[p]
    up = u[p]
    product = up
    if w != 0.0:
        product = up * (1.0 / w)
        if particles.drag_enabled != 0:
            product += up * (dt * particles.drag[p])
        xp = x0[p]
        for e in range(springs.offsets[p], springs.offsets[p + 1]):
            j = springs.neighbor[e]
            uj = wp.vec3(0.0)
            if control.inv_mass[j] != 0.0:
                uj = u[j]
            k, c = spring_jacobians(xp, x0[j], springs.rest_length[e], springs.stiffness[e], springs.damping[e])
            product += (k * (dt * dt) + c * dt) * (up - uj)
    return product


@wp.kernel
def implicit_matvec(
    # Model:
    springs: CsrSprings,
    particles: ParticleModel,
    # State in: the positions the system is linearised at
    x0: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In: z = alpha A u + beta y
    dt: float,
    u: wp.array(dtype=wp.vec3),
    y: wp.array(dtype=wp.vec3),
    alpha: float,
    beta: float,
    # Out:
    z: wp.array(dtype=wp.vec3),
):
    """The system matrix times u, matrix-free, for warp.optim's CG (one thread per particle)."""
    p = wp.tid()
    z[p] = system_row(springs, particles, control, x0, dt, u, p) * alpha + y[p] * beta


@wp.kernel
def implicit_cg_serial(
    # Model:
    springs: CsrSprings,
    particles: ParticleModel,
    # State in:
    x0: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In:
    dt: float,
    rhs: wp.array(dtype=wp.vec3),
    inv_diagonal: wp.array(dtype=wp.vec3),
    tolerance: float,
    max_iterations: int,
    # Scratch:
    residual: wp.array(dtype=wp.vec3),
    preconditioned: wp.array(dtype=wp.vec3),
    direction: wp.array(dtype=wp.vec3),
    product: wp.array(dtype=wp.vec3),
    # Out:
    dv: wp.array(dtype=wp.vec3),
    iterations: wp.array(dtype=int),
):
    """Jacobi-preconditioned CG from dv = 0 in one thread (launch dim 1): the CPU path.

    Stops when |r| <= tolerance |b| or after max_iterations; ``iterations[0]`` tells which.
    """
    n = rhs.shape[0]
    b_norm_sq = float(0.0)
    rz = float(0.0)
    for p in range(n):
        r = rhs[p]
        dv[p] = wp.vec3(0.0)
        residual[p] = r
        z = wp.cw_mul(inv_diagonal[p], r)
        preconditioned[p] = z
        direction[p] = z
        b_norm_sq += wp.dot(r, r)
        rz += wp.dot(r, z)
    threshold = tolerance * tolerance * b_norm_sq
    used = int(0)
    r_norm_sq = float(b_norm_sq)
    while used < max_iterations and r_norm_sq > threshold:
        p_ap = float(0.0)
        for p in range(n):
            ap = system_row(springs, particles, control, x0, dt, direction, p)
            product[p] = ap
            p_ap += wp.dot(direction[p], ap)
        if p_ap <= 0.0:
            break
        alpha = rz / p_ap
        r_norm_sq = float(0.0)
        rz_new = float(0.0)
        for p in range(n):
            dv[p] = dv[p] + direction[p] * alpha
            r = residual[p] - product[p] * alpha
            residual[p] = r
            z = wp.cw_mul(inv_diagonal[p], r)
            preconditioned[p] = z
            r_norm_sq += wp.dot(r, r)
            rz_new += wp.dot(r, z)
        beta = rz_new / rz
        rz = rz_new
        for p in range(n):
            direction[p] = preconditioned[p] + direction[p] * beta
        used += 1
    iterations[0] = used


@wp.kernel
def implicit_finish(
    # Model:
    particles: ParticleModel,
    # State in:
    x0: wp.array(dtype=wp.vec3),
    v0: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In:
    dv: wp.array(dtype=wp.vec3),
    dt: float,
    # State out:
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """v1 = v0 + dv, x1 = x0 + dt v1, then ground contact; pinned particles follow their pin velocity."""
    p = wp.tid()
    v1 = v0[p] + dv[p]
    x1, v1 = end_step(particles, control, p, x0[p], x0[p] + v1 * dt, v1, dt)
    x_out[p] = x1
    v_out[p] = v1


def implicit_system(springs: CsrSprings, particles: ParticleModel, x0: wp.array, v0: wp.array,
                    control: ControlInputs, dt: float, rhs: wp.array, inv_diagonal: wp.array, *,
                    record: bool = False):
    """The right-hand side and Jacobi preconditioner of the step's linear system (``implicit_rhs``)."""
    return launch(implicit_rhs, x0.shape[0], [springs, particles, x0, v0, control, dt], [rhs, inv_diagonal],
                  x0.device, record)


def multiply_system(springs: CsrSprings, particles: ParticleModel, x0: wp.array, control: ControlInputs,
                    dt: float, u: wp.array, y: wp.array, alpha: float, beta: float, z: wp.array, *,
                    record: bool = False):
    """z = alpha A u + beta y for the system linearised at x0 with step dt (``implicit_matvec``)."""
    return launch(implicit_matvec, x0.shape[0], [springs, particles, x0, control, dt, u, y, alpha, beta], [z],
                  x0.device, record)


def solve_system_serial(springs: CsrSprings, particles: ParticleModel, x0: wp.array, control: ControlInputs,
                        dt: float, rhs: wp.array, inv_diagonal: wp.array, tolerance: float, max_iterations: int,
                        scratch: list, dv: wp.array, iterations: wp.array, *, record: bool = False):
    """The whole CG solve in one thread (``implicit_cg_serial``); ``scratch`` is four particle vec3 arrays."""
    return launch(implicit_cg_serial, min(x0.shape[0], 1),
                  [springs, particles, x0, control, dt, rhs, inv_diagonal, tolerance, max_iterations, *scratch],
                  [dv, iterations], x0.device, record)


def finish_implicit(particles: ParticleModel, x0: wp.array, v0: wp.array, control: ControlInputs, dv: wp.array,
                    dt: float, x_out: wp.array, v_out: wp.array, *, record: bool = False):
    """v1 = v0 + dv, x1 = x0 + dt v1, then ground contact (``implicit_finish``)."""
    return launch(implicit_finish, x0.shape[0], [particles, x0, v0, control, dv, dt], [x_out, v_out], x0.device,
                  record)
