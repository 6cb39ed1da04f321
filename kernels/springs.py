"""Hooke springs with damping (the seed paper's equation 2)."""

import warp as wp

# Below this length [m] a spring has no usable direction; it then exerts no force.
SPRING_MIN_LENGTH = 1.0e-9


@wp.func
def spring_force(
    xi: wp.vec3,
    xj: wp.vec3,
    vi: wp.vec3,
    vj: wp.vec3,
    rest_length: float,
    stiffness: float,
    damping: float,
):
    """Force [N] on particle i of a spring i-j: ``[k_s (|l| - l0) + k_d (v . l/|l|)] l/|l|``.

    ``l = xj - xi`` and ``v = vj - vi``; the force on j is the negative. Zero when |l| is ~0.
    """
    l = xj - xi
    length = wp.length(l)
    if length < SPRING_MIN_LENGTH:
        return wp.vec3(0.0)
    direction = l / length
    magnitude = stiffness * (length - rest_length) + damping * wp.dot(vj - vi, direction)
    return direction * magnitude


@wp.func
def lattice_spring_force(
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    xi: wp.vec3,
    vi: wp.vec3,
    i: int,
    j: int,
    di: int,
    dj: int,
    nx: int,
    ny: int,
    rest_length: float,
    stiffness: float,
    damping: float,
):
    """Force [N] on lattice particle (i, j) from its neighbour (i + di, j + dj), zero off the lattice."""
    ni = i + di
    nj = j + dj
    if ni < 0 or ni >= nx or nj < 0 or nj >= ny:
        return wp.vec3(0.0)
    k = nj * nx + ni
    return spring_force(xi, x_in[k], vi, v_in[k], rest_length, stiffness, damping)


@wp.kernel
def eval_spring_forces(
    # Model
    spring_indices: wp.array(dtype=wp.vec2i),
    spring_rest_length: wp.array(dtype=float),
    spring_stiffness: wp.array(dtype=float),
    spring_damping: wp.array(dtype=float),
    # State in
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    # Out
    forces: wp.array(dtype=wp.vec3),
):
    """Scatter each spring's force onto both ends (atomic adds); used for diagnostics and energy tests."""
    s = wp.tid()
    ij = spring_indices[s]
    f = spring_force(
        x[ij[0]], x[ij[1]], v[ij[0]], v[ij[1]], spring_rest_length[s], spring_stiffness[s], spring_damping[s]
    )
    wp.atomic_add(forces, ij[0], f)
    wp.atomic_sub(forces, ij[1], f)
