"""Time integration of the particle lattice: forces, Euler update and ground contact fused per particle.

Each kernel gathers the spring forces acting on one particle (no atomics, so the result does not
depend on thread order), adds gravity, air damping and wind, integrates one step and resolves
ground contact. ``use_old_velocity`` selects the scheme:

- 0, symplectic Euler (the seed paper's equation 3): ``v1 = v0 + a dt``, ``x1 = x0 + v1 dt``;
- 1, forward (explicit) Euler: ``v1 = v0 + a dt``, ``x1 = x0 + v0 dt``.

Particles with inverse mass 0 are pinned: their position and velocity are copied unchanged.
"""

import warp as wp

from .particles import ControlInputs, ParticleModel, apply_ground, move_pinned
from .springs import (
    add_forward_lattice_springs,
    gather_interior_lattice_springs,
    lattice_spring_force,
    spring_force,
)

# Forward simulation only: no adjoint code, which halves compile time.
wp.set_module_options({"enable_backward": False})


@wp.func
def advance_particle(
    particles: ParticleModel,
    p: int,
    x0: wp.vec3,
    v0: wp.vec3,
    spring_total: wp.vec3,
    inv_mass: float,
    wind: wp.vec3,
    dt: float,
    use_old_velocity: int,
):
    """One Euler step for free particle p; returns the new position [m] and velocity [m/s].

    Air drag ``drag[p] * (wind - v0)`` is read only when ``drag_enabled`` (saves a load per particle).
    """
    force = spring_total
    if particles.drag_enabled != 0:
        force += particles.drag[p] * (wind - v0)
    v1 = v0 + (force * inv_mass + particles.gravity) * dt
    x1 = x0 + v1 * dt
    if use_old_velocity != 0:
        x1 = x0 + v0 * dt
    return apply_ground(particles, x1, v1)


@wp.kernel
def integrate_springs_csr(
    # Model
    adjacency_offsets: wp.array(dtype=int),
    adjacency_neighbor: wp.array(dtype=int),
    adjacency_rest_length: wp.array(dtype=float),
    adjacency_stiffness: wp.array(dtype=float),
    adjacency_damping: wp.array(dtype=float),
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
    """Any spring topology: particle i's springs are rows ``adjacency_offsets[i]:[i+1]`` (CSR)."""
    i = wp.tid()
    x0 = x_in[i]
    v0 = v_in[i]
    w = particles.inv_mass[i]
    if w == 0.0:
        x_pinned, v_pinned = move_pinned(control, i, x0, dt)
        x_out[i] = x_pinned
        v_out[i] = v_pinned
        return
    total = wp.vec3(0.0)
    for e in range(adjacency_offsets[i], adjacency_offsets[i + 1]):
        j = adjacency_neighbor[e]
        total += spring_force(
            x0, x_in[j], v0, v_in[j], adjacency_rest_length[e], adjacency_stiffness[e], adjacency_damping[e]
        )
    x1, v1 = advance_particle(particles, i, x0, v0, total, w, control.wind[0], dt, use_old_velocity)
    x_out[i] = x1
    v_out[i] = v1


@wp.func
def gather_edge_lattice_springs(
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    x0: wp.vec3,
    v0: wp.vec3,
    i: int,
    j: int,
    nx: int,
    ny: int,
    hi: float,
    hj: float,
    hd: float,
    stiffness: wp.vec3,
    damping: wp.vec3,
):
    """Force on lattice particle (i, j) near an edge from the springs that exist there."""
    ks = stiffness[0]
    kh = stiffness[1]
    kb = stiffness[2]
    ds = damping[0]
    dh = damping[1]
    db = damping[2]
    f = wp.vec3(0.0)
    # structural
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 1, 0, nx, ny, hi, ks, ds)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, -1, 0, nx, ny, hi, ks, ds)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 0, 1, nx, ny, hj, ks, ds)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 0, -1, nx, ny, hj, ks, ds)
    # shear
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 1, 1, nx, ny, hd, kh, dh)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, -1, -1, nx, ny, hd, kh, dh)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 1, -1, nx, ny, hd, kh, dh)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, -1, 1, nx, ny, hd, kh, dh)
    # bending
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 2, 0, nx, ny, 2.0 * hi, kb, db)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, -2, 0, nx, ny, 2.0 * hi, kb, db)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 0, 2, nx, ny, 2.0 * hj, kb, db)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 0, -2, nx, ny, 2.0 * hj, kb, db)
    return f


@wp.kernel
def integrate_springs_lattice(
    # Model
    nx: int,
    ny: int,
    spacing_i: float,
    spacing_j: float,
    stiffness: wp.vec3,
    damping: wp.vec3,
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
    """A regular nx x ny lattice, neighbours found by index arithmetic (no topology read from memory).

    Same physics as ``integrate_springs_csr`` for a cloth whose rest shape is the regular grid;
    ``stiffness`` and ``damping`` hold (structural, shear, bending) coefficients.
    """
    p = wp.tid()
    x0 = x_in[p]
    v0 = v_in[p]
    w = particles.inv_mass[p]
    if w == 0.0:
        x_pinned, v_pinned = move_pinned(control, p, x0, dt)
        x_out[p] = x_pinned
        v_out[p] = v_pinned
        return
    i = p % nx
    j = p / nx
    hi = spacing_i
    hj = spacing_j
    hd = wp.sqrt(hi * hi + hj * hj)
    f = wp.vec3(0.0)
    if i >= 2 and i + 2 < nx and j >= 2 and j + 2 < ny:
        f = gather_interior_lattice_springs(x_in, v_in, x0, v0, p, nx, wp.vec3(hi, hj, hd), stiffness, damping)
    else:
        f = gather_edge_lattice_springs(x_in, v_in, x0, v0, i, j, nx, ny, hi, hj, hd, stiffness, damping)
    x1, v1 = advance_particle(particles, p, x0, v0, f, w, control.wind[0], dt, use_old_velocity)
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
    nx: int,
    ny: int,
    spacing_i: float,
    spacing_j: float,
    stiffness: wp.vec3,
    damping: wp.vec3,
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
    rest = wp.vec3(spacing_i, spacing_j, wp.sqrt(spacing_i * spacing_i + spacing_j * spacing_j))
    w0 = control.wind[0]
    for j in range(ny):
        for i in range(nx):
            p = j * nx + i
            x0 = x_in[p]
            v0 = v_in[p]
            f = force_accumulator[p]
            force_accumulator[p] = wp.vec3(0.0)
            if i > 0 and i + 2 < nx and j + 2 < ny:
                f += add_forward_lattice_springs(x_in, v_in, x0, v0, p, nx, rest, stiffness, damping,
                                                 force_accumulator)
            else:
                f += add_forward_lattice_springs_at_edge(x_in, v_in, x0, v0, p, i, j, nx, ny, rest, stiffness,
                                                         damping, force_accumulator)
            w = particles.inv_mass[p]
            if w == 0.0:
                x_pinned, v_pinned = move_pinned(control, p, x0, dt)
                x_out[p] = x_pinned
                v_out[p] = v_pinned
            else:
                x1, v1 = advance_particle(particles, p, x0, v0, f, w, w0, dt, use_old_velocity)
                x_out[p] = x1
                v_out[p] = v1


@wp.kernel
def integrate_springs_csr_serial(
    # Model: springs stored once, at their lower-index end, rows forward_offsets[p]:[p+1]
    forward_offsets: wp.array(dtype=int),
    forward_neighbor: wp.array(dtype=int),
    forward_rest_length: wp.array(dtype=float),
    forward_stiffness: wp.array(dtype=float),
    forward_damping: wp.array(dtype=float),
    particles: ParticleModel,
    # Control
    control: ControlInputs,
    # State in
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    dt: float,
    use_old_velocity: int,
    particle_count: int,
    # Scratch: all zero on entry and on exit
    force_accumulator: wp.array(dtype=wp.vec3),
    # State out
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """Any topology in one thread (launch dim 1): the CPU path, as the lattice one above."""
    w0 = control.wind[0]
    for p in range(particle_count):
        x0 = x_in[p]
        v0 = v_in[p]
        f = force_accumulator[p]
        force_accumulator[p] = wp.vec3(0.0)
        for e in range(forward_offsets[p], forward_offsets[p + 1]):
            f += add_forward_spring(x_in, v_in, x0, v0, forward_neighbor[e], forward_rest_length[e],
                                    forward_stiffness[e], forward_damping[e], force_accumulator)
        w = particles.inv_mass[p]
        if w == 0.0:
            x_pinned, v_pinned = move_pinned(control, p, x0, dt)
            x_out[p] = x_pinned
            v_out[p] = v_pinned
        else:
            x1, v1 = advance_particle(particles, p, x0, v0, f, w, w0, dt, use_old_velocity)
            x_out[p] = x1
            v_out[p] = v1
