"""Loss kernels for differentiable runs: weighted squared distances of particles to targets, and Chamfer matching.

Every loss here is a sum of terms ``weight * |x[particle] - target|^2`` added into one value per
world (``loss[world]``), so the adjoint of a term is ``2 weight (x - target)`` on its particle.
Chamfer's nearest neighbours are found by ``nearest_candidates`` outside the tape (an argmin has
no derivative; the loss differentiates the matched pairs, the usual subgradient of a minimum).
"""

import warp as wp


@wp.kernel
def squared_distance_loss(
    # State in:
    x: wp.array(dtype=wp.vec3),
    # In: one row per term
    particle: wp.array(dtype=int),
    target: wp.array(dtype=wp.vec3),
    weight: wp.array(dtype=float),
    world: wp.array(dtype=int),
    # Out:
    loss: wp.array(dtype=float),
):
    """``loss[world[t]] += weight[t] |x[particle[t]] - target[t]|^2`` for every term t."""
    t = wp.tid()
    d = x[particle[t]] - target[t]
    wp.atomic_add(loss, world[t], weight[t] * wp.dot(d, d))


@wp.kernel(enable_backward=False)
def nearest_candidates(
    # State in: the points searched from and among (either may be the particles)
    queries: wp.array(dtype=wp.vec3),
    candidates: wp.array(dtype=wp.vec3),
    # In:
    query_world: wp.array(dtype=int),
    candidate_start: wp.array(dtype=int),
    # Out:
    nearest: wp.array(dtype=int),
):
    """For each query, the index of the nearest candidate of its world (``candidate_start[w]:[w + 1]``), brute force."""
    q = wp.tid()
    w = query_world[q]
    point = queries[q]
    best = int(-1)
    best_distance = float(3.4e38)
    for c in range(candidate_start[w], candidate_start[w + 1]):
        d = candidates[c] - point
        distance = wp.dot(d, d)
        if distance < best_distance:
            best_distance = distance
            best = c
    nearest[q] = best


@wp.kernel
def matched_distance_loss(
    # State in:
    x: wp.array(dtype=wp.vec3),
    # In: the point clouds of every world, the matches of nearest_candidates, weights per world
    points: wp.array(dtype=wp.vec3),
    nearest: wp.array(dtype=int),
    from_particles: int,
    weight: wp.array(dtype=float),
    world: wp.array(dtype=int),
    # Out:
    loss: wp.array(dtype=float),
):
    """A Chamfer half: ``from_particles`` 1: term t is particle t and its nearest point; 0: point t and its
    nearest particle.

    ``loss[world[t]] += weight[world[t]] |x - point|^2``; a term without a match (nearest -1) adds nothing.
    """
    t = wp.tid()
    match = nearest[t]
    if match >= 0:
        w = world[t]
        d = wp.vec3(0.0)
        if from_particles != 0:
            d = x[t] - points[match]
        else:
            d = x[match] - points[t]
        wp.atomic_add(loss, w, weight[w] * wp.dot(d, d))
