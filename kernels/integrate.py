"""Euler time integration: forces, update and ground contact fused into one pass per substep.

``use_old_velocity`` selects the scheme:

- 0, symplectic Euler (the seed paper's equation 3): ``v1 = v0 + a dt``, ``x1 = x0 + v1 dt``;
- 1, forward (explicit) Euler: ``v1 = v0 + a dt``, ``x1 = x0 + v0 dt``.

Two traversals: ``integrate_euler_parallel`` (one thread per particle gathering its springs, the
GPU's way; generic over ``LatticeSprings`` and ``CsrSprings``) and the serial pass (one thread
visiting particles in index order, each spring evaluated once, the CPU's way):
``integrate_euler_serial`` for CSR rows (``CsrSprings`` or ``PackedCsrSprings``) and
``integrate_euler_serial_lattice`` for a lattice, which carries the neighbours it has read along
a row (their bodies are the funcs ``euler_serial_rows_pass`` and ``euler_serial_lattice_pass``,
which ``fused_step`` runs too). Pinned particles (inverse mass 0) move with their pin velocity.
``integrate_euler`` launches the one asked for.
"""

from typing import Any

import warp as wp

from .forces import (
    CsrSprings,
    LatticeSprings,
    PackedCsrSprings,
    add_forward_springs,
    lattice_rest,
    particle_acceleration,
    serial_rows,
    spring_total,
)
from .launch import launch, variant
from .particles import ControlInputs, ParticleModel, apply_ground, move_pinned
from .springs import add_forward_lattice_springs_of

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
    """One Euler step of particle p, then ground contact; a pinned one (inv_mass 0) follows its pin velocity."""
    if inv_mass == 0.0:
        return move_pinned(control, p, x0, dt)
    v1 = v0 + particle_acceleration(particles, control, p, v0, spring_total, inv_mass) * dt
    x1 = x0 + v1 * dt
    if use_old_velocity != 0:
        x1 = x0 + v0 * dt
    return apply_ground(particles, x1, v1)


@wp.kernel
def integrate_euler_parallel(
    # Model:
    springs: Any,
    particles: ParticleModel,
    # State in:
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In:
    dt: float,
    use_old_velocity: int,
    # State out:
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """One thread per particle, gathering its springs (a lattice's by index arithmetic, no topology read)."""
    p = wp.tid()
    x0 = x_in[p]
    v0 = v_in[p]
    w = control.inv_mass[p]
    total = wp.vec3(0.0)
    if w != 0.0:
        total = spring_total(springs, x_in, v_in, x0, v0, p)
    x1, v1 = advance_particle(particles, control, p, x0, v0, total, w, dt, use_old_velocity)
    x_out[p] = x1
    v_out[p] = v1


@wp.func
def euler_serial_rows_pass(
    springs: Any,
    particles: ParticleModel,
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    control: ControlInputs,
    dt: float,
    use_old_velocity: int,
    force_accumulator: wp.array(dtype=wp.vec3),
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """``integrate_euler_serial``'s pass in the calling thread (also run by ``kernels.fused_step``).

    Particles are visited in index order; each spring is evaluated once, at its lower-index end,
    and its reaction is stored for the higher end. When particle p is visited every spring to a
    lower index has already been added, so p is integrated at once: one pass, no atomics.
    """
    rest = lattice_rest(springs)
    row_length, rows, rows_per_world = serial_rows(springs, x_in.shape[0])
    # Row by row with while loops: no division per particle for its lattice (i, j), and none of
    # range()'s step tests (see strain_limit); p still runs 0, 1, 2, ... in index order.
    p = int(0)
    row = int(0)
    j = int(0)  # the row within its world
    while row < rows:
        i = int(0)
        while i < row_length:
            x0 = x_in[p]
            v0 = v_in[p]
            reactions = force_accumulator[p]
            force_accumulator[p] = wp.vec3(0.0)
            f = add_forward_springs(springs, rest, x_in, v_in, x0, v0, p, i, j, reactions, force_accumulator)
            x1, v1 = advance_particle(particles, control, p, x0, v0, f, control.inv_mass[p], dt, use_old_velocity)
            x_out[p] = x1
            v_out[p] = v1
            p += 1
            i += 1
        row += 1
        j += 1
        if j == rows_per_world:
            j = 0


@wp.func
def euler_serial_lattice_pass(
    springs: LatticeSprings,
    particles: ParticleModel,
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    control: ControlInputs,
    dt: float,
    use_old_velocity: int,
    force_accumulator: wp.array(dtype=wp.vec3),
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """``integrate_euler_serial_lattice``'s pass in the calling thread: ``euler_serial_rows_pass``'s visits and
    arithmetic for a lattice, fewer reads.

    Walking a row, an interior particle's forward neighbours p+1, p+nx-1 and p+nx were the previous
    one's p+2, p+nx and p+nx+1: they are carried over, so each interior particle reads three new
    neighbours (p+2, p+nx+1, p+2nx) instead of six. The values are the same, so is the result, bit for bit.
    """
    rest = lattice_rest(springs)
    nx = springs.nx
    ny = springs.ny
    rows = x_in.shape[0] / nx
    p = int(0)
    row = int(0)
    j = int(0)  # the row within its world
    # the forward neighbours of the last interior particle: +1, +2, +nx-1, +nx, +nx+1
    x1 = wp.vec3(0.0)
    v1 = wp.vec3(0.0)
    x2 = wp.vec3(0.0)
    v2 = wp.vec3(0.0)
    xa = wp.vec3(0.0)
    va = wp.vec3(0.0)
    xb = wp.vec3(0.0)
    vb = wp.vec3(0.0)
    xc = wp.vec3(0.0)
    vc = wp.vec3(0.0)
    while row < rows:
        interior_row = j + 2 < ny
        i = int(0)
        while i < nx:
            x0 = x_in[p]
            v0 = v_in[p]
            reactions = force_accumulator[p]
            force_accumulator[p] = wp.vec3(0.0)
            f = wp.vec3(0.0)
            if interior_row and i > 0 and i + 2 < nx:
                if i == 1:  # the row's first interior particle: nothing to carry over
                    x1 = x_in[p + 1]
                    v1 = v_in[p + 1]
                    x2 = x_in[p + 2]
                    v2 = v_in[p + 2]
                    xa = x_in[p + nx - 1]
                    va = v_in[p + nx - 1]
                    xb = x_in[p + nx]
                    vb = v_in[p + nx]
                    xc = x_in[p + nx + 1]
                    vc = v_in[p + nx + 1]
                else:
                    x1 = x2
                    v1 = v2
                    xa = xb
                    va = vb
                    xb = xc
                    vb = vc
                    x2 = x_in[p + 2]
                    v2 = v_in[p + 2]
                    xc = x_in[p + nx + 1]
                    vc = v_in[p + nx + 1]
                f = reactions + add_forward_lattice_springs_of(
                    x0, v0, x1, v1, x2, v2, xa, va, xb, vb, xc, vc, x_in[p + 2 * nx], v_in[p + 2 * nx], p, nx,
                    rest, springs.stiffness, springs.damping, force_accumulator)
            else:
                f = add_forward_springs(springs, rest, x_in, v_in, x0, v0, p, i, j, reactions, force_accumulator)
            x1_out, v1_out = advance_particle(particles, control, p, x0, v0, f, control.inv_mass[p], dt,
                                              use_old_velocity)
            x_out[p] = x1_out
            v_out[p] = v1_out
            p += 1
            i += 1
        row += 1
        j += 1
        if j == ny:
            j = 0


@wp.kernel
def integrate_euler_serial(
    # Model: CSR springs hold each spring once, at its lower-index end
    springs: Any,
    particles: ParticleModel,
    # State in:
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In:
    dt: float,
    use_old_velocity: int,
    # Scratch: all zero on entry and on exit
    force_accumulator: wp.array(dtype=wp.vec3),
    # State out:
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """The step in one thread (launch dim 1), the CPU path: ``euler_serial_rows_pass``."""
    euler_serial_rows_pass(springs, particles, x_in, v_in, control, dt, use_old_velocity, force_accumulator, x_out,
                           v_out)


@wp.kernel
def integrate_euler_serial_lattice(
    # Model:
    springs: LatticeSprings,
    particles: ParticleModel,
    # State in:
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In:
    dt: float,
    use_old_velocity: int,
    # Scratch: all zero on entry and on exit
    force_accumulator: wp.array(dtype=wp.vec3),
    # State out:
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """``integrate_euler_serial`` for a lattice (launch dim 1): ``euler_serial_lattice_pass``."""
    euler_serial_lattice_pass(springs, particles, x_in, v_in, control, dt, use_old_velocity, force_accumulator,
                              x_out, v_out)


for _springs in (LatticeSprings, CsrSprings):
    wp.overload(integrate_euler_parallel, {"springs": _springs})
# A lattice's serial pass is integrate_euler_serial_lattice.
for _springs in (CsrSprings, PackedCsrSprings):
    wp.overload(integrate_euler_serial, {"springs": _springs})


def integrate_euler(springs, particles: ParticleModel, x_in: wp.array, v_in: wp.array, control: ControlInputs,
                    dt: float, use_old_velocity: int, x_out: wp.array, v_out: wp.array, *,
                    force_accumulator: wp.array | None = None, fast_math: bool = False, grid_stride: bool = True,
                    record: bool = False):
    """One Euler step of every particle: serial when given the zeroed ``force_accumulator`` scratch, else parallel.

    springs: ``LatticeSprings`` or ``CsrSprings`` (for the serial pass, the forward rows, best as
    ``PackedCsrSprings``: the same arithmetic with fewer reads). fast_math and
    grid_stride pick a build of the parallel kernel (see ``launch.variant``). With ``record``, returns
    the recorded launch (a zero-argument callable); nothing for zero particles.
    """
    count = x_in.shape[0]
    head = [springs, particles, x_in, v_in, control, dt, use_old_velocity]
    if force_accumulator is not None:
        kernel = integrate_euler_serial_lattice if isinstance(springs, LatticeSprings.cls) else integrate_euler_serial
        return launch(kernel, min(count, 1), [*head, force_accumulator], [x_out, v_out], x_in.device, record)
    kernel = variant(integrate_euler_parallel, fast_math=fast_math, grid_stride=grid_stride)
    return launch(kernel, count, head, [x_out, v_out], x_in.device, record)
