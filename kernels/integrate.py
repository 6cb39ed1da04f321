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
from .springs import add_forward_lattice_springs, spring_force, sum_three_masked_springs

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
def load_lattice_state(
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    base: int,
    nx: int,
    ny: int,
    i: int,
    j: int,
):
    """(x, v) of lattice particle (i, j) of the world starting at ``base``; zeros off the lattice (not read)."""
    if i < 0 or i >= nx or j < 0 or j >= ny:
        return wp.vec3(0.0), wp.vec3(0.0)
    k = base + j * nx + i
    return x_in[k], v_in[k]


@wp.kernel
def integrate_springs_lattice_strips(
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
    rows_per_thread: int,
    # State out
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """A regular lattice, one thread per column strip of ``rows_per_thread`` rows.

    Launch with dim = worlds * ceil(ny / rows_per_thread) * nx; neighbouring threads take
    neighbouring columns, so every row load is coalesced. Walking up its strip, a thread keeps the
    13 particles of the spring stencil (rows j-2..j+2) in registers and loads only the 5 that
    enter it per row, instead of the 13 a one-particle thread reads: fewer loads for the same
    springs. Springs are summed in the order of ``gather_interior_lattice_springs``.
    """
    tid = wp.tid()
    nx = springs.nx
    ny = springs.ny
    strips = (ny + rows_per_thread - 1) / rows_per_thread
    i = tid % nx
    strip = (tid / nx) % strips
    base = (tid / (nx * strips)) * nx * ny
    j_begin = strip * rows_per_thread
    j_end = wp.min(j_begin + rows_per_thread, ny)
    rest = lattice_rest(springs)
    hi = rest[0]
    hj = rest[1]
    hd = rest[2]
    ks = springs.stiffness[0]
    kh = springs.stiffness[1]
    kb = springs.stiffness[2]
    ds = springs.damping[0]
    dh = springs.damping[1]
    db = springs.damping[2]
    left2 = i >= 2
    left1 = i >= 1
    right1 = i + 1 < nx
    right2 = i + 2 < nx
    # The stencil around row j: m2 = (i, j-2); m1 = (i-1..i+1, j-1); r0 = (i-2..i+2, j);
    # p1 = (i-1..i+1, j+1); p2 = (i, j+2).
    xm2, vm2 = load_lattice_state(x_in, v_in, base, nx, ny, i, j_begin - 2)
    xm1a, vm1a = load_lattice_state(x_in, v_in, base, nx, ny, i - 1, j_begin - 1)
    xm1b, vm1b = load_lattice_state(x_in, v_in, base, nx, ny, i, j_begin - 1)
    xm1c, vm1c = load_lattice_state(x_in, v_in, base, nx, ny, i + 1, j_begin - 1)
    xr0a, vr0a = load_lattice_state(x_in, v_in, base, nx, ny, i - 2, j_begin)
    xr0b, vr0b = load_lattice_state(x_in, v_in, base, nx, ny, i - 1, j_begin)
    xr0c, vr0c = load_lattice_state(x_in, v_in, base, nx, ny, i, j_begin)
    xr0d, vr0d = load_lattice_state(x_in, v_in, base, nx, ny, i + 1, j_begin)
    xr0e, vr0e = load_lattice_state(x_in, v_in, base, nx, ny, i + 2, j_begin)
    xp1a, vp1a = load_lattice_state(x_in, v_in, base, nx, ny, i - 1, j_begin + 1)
    xp1b, vp1b = load_lattice_state(x_in, v_in, base, nx, ny, i, j_begin + 1)
    xp1c, vp1c = load_lattice_state(x_in, v_in, base, nx, ny, i + 1, j_begin + 1)
    xp2, vp2 = load_lattice_state(x_in, v_in, base, nx, ny, i, j_begin + 2)
    for j in range(j_begin, j_end):
        p = base + j * nx + i
        down2 = j >= 2
        down1 = j >= 1
        up1 = j + 1 < ny
        up2 = j + 2 < ny
        x0 = xr0c
        v0 = vr0c
        w = particles.inv_mass[p]
        x1 = wp.vec3(0.0)
        v1 = wp.vec3(0.0)
        if w == 0.0:
            x1, v1 = move_pinned(control, p, x0, dt)
        else:
            f = sum_three_masked_springs(xr0d, vr0d, right1, xr0b, vr0b, left1, xp1b, vp1b, up1, x0, v0,
                                         wp.vec3(hi, hi, hj), wp.vec3(ks, ks, ks), wp.vec3(ds, ds, ds))
            f += sum_three_masked_springs(xm1b, vm1b, down1, xp1c, vp1c, right1 and up1, xm1a, vm1a,
                                          left1 and down1, x0, v0,
                                          wp.vec3(hj, hd, hd), wp.vec3(ks, kh, kh), wp.vec3(ds, dh, dh))
            f += sum_three_masked_springs(xp1a, vp1a, left1 and up1, xm1c, vm1c, right1 and down1, xr0e, vr0e,
                                          right2, x0, v0,
                                          wp.vec3(hd, hd, 2.0 * hi), wp.vec3(kh, kh, kb), wp.vec3(dh, dh, db))
            f += sum_three_masked_springs(xr0a, vr0a, left2, xp2, vp2, up2, xm2, vm2, down2, x0, v0,
                                          wp.vec3(2.0 * hi, 2.0 * hj, 2.0 * hj), wp.vec3(kb, kb, kb),
                                          wp.vec3(db, db, db))
            x1, v1 = advance_particle(particles, control, p, x0, v0, f, w, dt, use_old_velocity)
        x_out[p] = x1
        v_out[p] = v1
        # Slide the stencil one row up: reuse 8 of its particles, load the 5 that enter.
        xm2 = xm1b
        vm2 = vm1b
        xm1a = xr0b
        vm1a = vr0b
        xm1b = xr0c
        vm1b = vr0c
        xm1c = xr0d
        vm1c = vr0d
        xr0a, vr0a = load_lattice_state(x_in, v_in, base, nx, ny, i - 2, j + 1)
        xr0b = xp1a
        vr0b = vp1a
        xr0c = xp1b
        vr0c = vp1b
        xr0d = xp1c
        vr0d = vp1c
        xr0e, vr0e = load_lattice_state(x_in, v_in, base, nx, ny, i + 2, j + 1)
        xp1a, vp1a = load_lattice_state(x_in, v_in, base, nx, ny, i - 1, j + 2)
        xp1b = xp2
        vp1b = vp2
        xp1c, vp1c = load_lattice_state(x_in, v_in, base, nx, ny, i + 1, j + 2)
        xp2, vp2 = load_lattice_state(x_in, v_in, base, nx, ny, i, j + 3)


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


_VARIANTS: dict = {}


def kernel_variant(kernel: wp.Kernel, fast_math: bool = False, grid_stride: bool = True) -> wp.Kernel:
    """``kernel`` compiled in a module of its own with CUDA fast math and/or without the grid-stride loop.

    fast_math: approximate square root and division, denormals flushed to zero (CUDA only; the CPU
        build is unchanged). grid_stride=False: one thread per launched item, no grid-stride loop
        (less per-thread overhead). With the defaults, ``kernel`` itself is returned.
    """
    if not fast_math and grid_stride:
        return kernel
    key = (kernel.key, bool(fast_math), bool(grid_stride))
    if key not in _VARIANTS:
        name = kernel.key + ("_fast_math" if fast_math else "") + ("" if grid_stride else "_lean")
        _VARIANTS[key] = wp.kernel(kernel.func, name=name, module="unique", grid_stride=grid_stride,
                                   module_options={"fast_math": bool(fast_math), "enable_backward": False})
    return _VARIANTS[key]
