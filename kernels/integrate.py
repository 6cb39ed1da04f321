"""Euler time integration: forces, update and ground contact fused into one pass per substep.

``use_old_velocity`` selects the scheme:

- 0, symplectic Euler (the seed paper's equation 3): ``v1 = v0 + a dt``, ``x1 = x0 + v1 dt``;
- 1, forward (explicit) Euler: ``v1 = v0 + a dt``, ``x1 = x0 + v0 dt``.

The parallel kernels (one thread per particle, the GPU's way) gather each particle's springs.
The serial kernels (one thread, the CPU's way) visit particles in index order and evaluate each
spring once. Pinned particles (inverse mass 0) move with their prescribed pin velocity.
"""

import warp as wp

from .forces import (
    CsrSprings,
    LatticeSprings,
    csr_spring_total,
    lattice_rest,
    lattice_spring_total,
    particle_acceleration,
)
from .particles import ControlInputs, ParticleModel, apply_ground, move_pinned
from .springs import add_forward_lattice_springs, spring_force

# Forward simulation only: no adjoint code, which halves compile time.
wp.set_module_options({"enable_backward": False})


@wp.func
def advance_particle(
    particles: ParticleModel,
    control: ControlInputs,
    p: int,
    x0: wp.vec3,
    v0: wp.vec3,
    spring_total: wp.vec3,
    inv_mass: float,
    dt: float,
    use_old_velocity: int,
):
    """One Euler step for free particle p, then ground contact; returns position [m] and velocity [m/s]."""
    v1 = v0 + particle_acceleration(particles, control, p, v0, spring_total, inv_mass) * dt
    x1 = x0 + v1 * dt
    if use_old_velocity != 0:
        x1 = x0 + v0 * dt
    return apply_ground(particles, x1, v1)


@wp.kernel
def integrate_springs_csr(
    # Model
    springs: CsrSprings,
    particles: ParticleModel,
    # Control
    control: ControlInputs,
    # State in
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    dt: float,
    use_old_velocity: int,
    # State out
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """Any spring topology, one thread per particle."""
    p = wp.tid()
    x0 = x_in[p]
    v0 = v_in[p]
    w = particles.inv_mass[p]
    x1 = wp.vec3(0.0)
    v1 = wp.vec3(0.0)
    if w == 0.0:
        x1, v1 = move_pinned(control, p, x0, dt)
    else:
        total = csr_spring_total(springs, x_in, v_in, x0, v0, p)
        x1, v1 = advance_particle(particles, control, p, x0, v0, total, w, dt, use_old_velocity)
    x_out[p] = x1
    v_out[p] = v1


@wp.kernel
def integrate_springs_lattice(
    # Model
    springs: LatticeSprings,
    particles: ParticleModel,
    # Control
    control: ControlInputs,
    # State in
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    dt: float,
    use_old_velocity: int,
    # State out
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """A regular lattice, one thread per particle, neighbours by index arithmetic (no topology read)."""
    p = wp.tid()
    x0 = x_in[p]
    v0 = v_in[p]
    w = particles.inv_mass[p]
    x1 = wp.vec3(0.0)
    v1 = wp.vec3(0.0)
    if w == 0.0:
        x1, v1 = move_pinned(control, p, x0, dt)
    else:
        total = lattice_spring_total(springs, x_in, v_in, x0, v0, p)
        x1, v1 = advance_particle(particles, control, p, x0, v0, total, w, dt, use_old_velocity)
    x_out[p] = x1
    v_out[p] = v1


@wp.func
def add_forward_spring(
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    xp: wp.vec3,
    vp: wp.vec3,
    q: int,
    rest_length: float,
    stiffness: float,
    damping: float,
    force_accumulator: wp.array(dtype=wp.vec3),
):
    """Force on p of spring p-q (q > p); the reaction is stored for q, which is visited later."""
    f = spring_force(xp, x_in[q], vp, v_in[q], rest_length, stiffness, damping)
    force_accumulator[q] = force_accumulator[q] - f
    return f


@wp.func
def add_forward_lattice_springs_at_edge(
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    x0: wp.vec3,
    v0: wp.vec3,
    p: int,
    i: int,
    j: int,
    nx: int,
    ny: int,
    rest: wp.vec3,
    stiffness: wp.vec3,
    damping: wp.vec3,
    force_accumulator: wp.array(dtype=wp.vec3),
):
    """Forward springs of a lattice particle near the edge, where some neighbours are missing."""
    hi = rest[0]
    hj = rest[1]
    hd = rest[2]
    ks = stiffness[0]
    kh = stiffness[1]
    kb = stiffness[2]
    ds = damping[0]
    dh = damping[1]
    db = damping[2]
    f = wp.vec3(0.0)
    if i + 1 < nx:
        f += add_forward_spring(x_in, v_in, x0, v0, p + 1, hi, ks, ds, force_accumulator)
    if i + 2 < nx:
        f += add_forward_spring(x_in, v_in, x0, v0, p + 2, 2.0 * hi, kb, db, force_accumulator)
    if j + 1 < ny:
        f += add_forward_spring(x_in, v_in, x0, v0, p + nx, hj, ks, ds, force_accumulator)
        if i + 1 < nx:
            f += add_forward_spring(x_in, v_in, x0, v0, p + nx + 1, hd, kh, dh, force_accumulator)
        if i > 0:
            f += add_forward_spring(x_in, v_in, x0, v0, p + nx - 1, hd, kh, dh, force_accumulator)
    if j + 2 < ny:
        f += add_forward_spring(x_in, v_in, x0, v0, p + 2 * nx, 2.0 * hj, kb, db, force_accumulator)
    return f


@wp.kernel
def integrate_springs_lattice_serial(
    # Model
    springs: LatticeSprings,
    particles: ParticleModel,
    # Control
    control: ControlInputs,
    # State in
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    dt: float,
    use_old_velocity: int,
    # Scratch: all zero on entry and on exit
    force_accumulator: wp.array(dtype=wp.vec3),
    # State out
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """The lattice step in one thread (launch dim 1): the CPU path.

    Particles are visited in index order; each spring is evaluated once, at its lower-index end,
    and its reaction is stored for the higher end. When particle p is visited every spring to a
    lower index has already been added, so p is integrated at once: one pass, no atomics.
    """
    nx = springs.nx
    ny = springs.ny
    rest = lattice_rest(springs)
    for row in range(ny * springs.worlds):
        j = row % ny  # the row within its world: worlds follow one another
        for i in range(nx):
            p = row * nx + i
            x0 = x_in[p]
            v0 = v_in[p]
            f = force_accumulator[p]
            force_accumulator[p] = wp.vec3(0.0)
            if i > 0 and i + 2 < nx and j + 2 < ny:
                f += add_forward_lattice_springs(x_in, v_in, x0, v0, p, nx, rest, springs.stiffness,
                                                 springs.damping, force_accumulator)
            else:
                f += add_forward_lattice_springs_at_edge(x_in, v_in, x0, v0, p, i, j, nx, ny, rest,
                                                         springs.stiffness, springs.damping, force_accumulator)
            w = particles.inv_mass[p]
            x1 = wp.vec3(0.0)
            v1 = wp.vec3(0.0)
            if w == 0.0:
                x1, v1 = move_pinned(control, p, x0, dt)
            else:
                x1, v1 = advance_particle(particles, control, p, x0, v0, f, w, dt, use_old_velocity)
            x_out[p] = x1
            v_out[p] = v1


@wp.kernel
def integrate_springs_csr_serial(
    # Model: each spring once, at its lower-index end
    springs: CsrSprings,
    particles: ParticleModel,
    # Control
    control: ControlInputs,
    # State in
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    dt: float,
    use_old_velocity: int,
    # Scratch: all zero on entry and on exit
    force_accumulator: wp.array(dtype=wp.vec3),
    # State out
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """Any topology in one thread (launch dim 1): the CPU path, as the lattice one above."""
    for p in range(x_in.shape[0]):
        x0 = x_in[p]
        v0 = v_in[p]
        f = force_accumulator[p]
        force_accumulator[p] = wp.vec3(0.0)
        for e in range(springs.offsets[p], springs.offsets[p + 1]):
            f += add_forward_spring(x_in, v_in, x0, v0, springs.neighbor[e], springs.rest_length[e],
                                    springs.stiffness[e], springs.damping[e], force_accumulator)
        w = particles.inv_mass[p]
        x1 = wp.vec3(0.0)
        v1 = wp.vec3(0.0)
        if w == 0.0:
            x1, v1 = move_pinned(control, p, x0, dt)
        else:
            x1, v1 = advance_particle(particles, control, p, x0, v0, f, w, dt, use_old_velocity)
        x_out[p] = x1
        v_out[p] = v1
