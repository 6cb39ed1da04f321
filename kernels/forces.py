"""Per-particle forces and accelerations, shared by every integrator.

A spring topology comes as one of two structs: ``LatticeSprings`` (a regular nx x ny lattice,
neighbours by index arithmetic) or ``CsrSprings`` (any topology as per-particle rows). The
``*_spring_total`` functions gather all springs acting on one particle, without atomics.
"""

import warp as wp

from .particles import ControlInputs, ParticleModel
from .springs import gather_interior_lattice_springs, lattice_spring_force, spring_force

wp.set_module_options({"enable_backward": False})


@wp.struct
class LatticeSprings:
    """A regular lattice: particle (i, j) = j * nx + i, spacings [m] along i and j.

    stiffness, damping: (structural, shear, bending) coefficients [N/m], [N s/m].
    worlds: copies of the lattice one after another (world w's particles start at w * nx * ny).
    """

    nx: int
    ny: int
    worlds: int
    spacing_i: float
    spacing_j: float
    stiffness: wp.vec3
    damping: wp.vec3


@wp.struct
class CsrSprings:
    """Springs as rows per particle: particle p's rows are ``offsets[p]:offsets[p + 1]``.

    neighbor: the other end; rest_length [m], stiffness [N/m], damping [N s/m] per row.
    """

    offsets: wp.array(dtype=int)
    neighbor: wp.array(dtype=int)
    rest_length: wp.array(dtype=float)
    stiffness: wp.array(dtype=float)
    damping: wp.array(dtype=float)


@wp.func
def gather_edge_lattice_springs(
    springs: LatticeSprings,
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    x0: wp.vec3,
    v0: wp.vec3,
    i: int,
    j: int,
    base: int,
    rest: wp.vec3,
):
    """Force on lattice particle (i, j) of the world starting at ``base``, near an edge."""
    nx = springs.nx
    ny = springs.ny
    hi = rest[0]
    hj = rest[1]
    hd = rest[2]
    ks = springs.stiffness[0]
    kh = springs.stiffness[1]
    kb = springs.stiffness[2]
    ds = springs.damping[0]
    dh = springs.damping[1]
    db = springs.damping[2]
    f = wp.vec3(0.0)
    # structural
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 1, 0, nx, ny, base, hi, ks, ds)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, -1, 0, nx, ny, base, hi, ks, ds)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 0, 1, nx, ny, base, hj, ks, ds)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 0, -1, nx, ny, base, hj, ks, ds)
    # shear
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 1, 1, nx, ny, base, hd, kh, dh)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, -1, -1, nx, ny, base, hd, kh, dh)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 1, -1, nx, ny, base, hd, kh, dh)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, -1, 1, nx, ny, base, hd, kh, dh)
    # bending
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 2, 0, nx, ny, base, 2.0 * hi, kb, db)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, -2, 0, nx, ny, base, 2.0 * hi, kb, db)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 0, 2, nx, ny, base, 2.0 * hj, kb, db)
    f += lattice_spring_force(x_in, v_in, x0, v0, i, j, 0, -2, nx, ny, base, 2.0 * hj, kb, db)
    return f


@wp.func
def lattice_rest(springs: LatticeSprings):
    """(along i, along j, diagonal) rest lengths [m] of the lattice."""
    hi = springs.spacing_i
    hj = springs.spacing_j
    return wp.vec3(hi, hj, wp.sqrt(hi * hi + hj * hj))


@wp.func
def lattice_spring_total(
    springs: LatticeSprings,
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    x0: wp.vec3,
    v0: wp.vec3,
    p: int,
):
    """Total spring force [N] on lattice particle p (interior particles take the branch-free path)."""
    nx = springs.nx
    i = p % nx
    row = p / nx
    j = row % springs.ny  # the row within p's world
    rest = lattice_rest(springs)
    if i >= 2 and i + 2 < nx and j >= 2 and j + 2 < springs.ny:
        return gather_interior_lattice_springs(x_in, v_in, x0, v0, p, nx, rest, springs.stiffness, springs.damping)
    return gather_edge_lattice_springs(springs, x_in, v_in, x0, v0, i, j, (row - j) * nx, rest)


@wp.func
def csr_spring_total(
    springs: CsrSprings,
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    x0: wp.vec3,
    v0: wp.vec3,
    p: int,
):
    """Total spring force [N] on particle p from its CSR rows."""
    total = wp.vec3(0.0)
    for e in range(springs.offsets[p], springs.offsets[p + 1]):
        j = springs.neighbor[e]
        total += spring_force(x0, x_in[j], v0, v_in[j], springs.rest_length[e], springs.stiffness[e],
                              springs.damping[e])
    return total


@wp.func
def particle_acceleration(
    particles: ParticleModel,
    control: ControlInputs,
    p: int,
    v0: wp.vec3,
    spring_total: wp.vec3,
    inv_mass: float,
):
    """Acceleration [m s^-2] of free particle p: springs, air drag towards the wind, gravity.

    Air drag ``drag[p] * (wind - v0)`` is read only when ``drag_enabled`` (saves a load per particle).
    """
    force = spring_total
    if particles.drag_enabled != 0:
        force += particles.drag[p] * (control.wind[0] - v0)
    return force * inv_mass + particles.gravity
