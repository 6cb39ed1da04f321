"""Differentiable particle-triangle self-contact for ``wc.diff``: the Simulator's ``triangle_response``
over a fixed list of (particle, triangle) candidates, with every function written with one return.

The arithmetic is ``triangle_contact.triangle_response``'s: the point of the triangle closest to the
particle (Ericson's regions: a corner, an edge, the face), and if it is closer than the thickness
h the particle and the triangle are pushed apart along their offset n, shared by the generalized
inverse mass ``w_p + sum_k b_k^2 w_k`` (b the barycentric weights), with the layers' Coulomb friction
(``self_contact.friction_change``); the corners take ``w_k b_k`` of the push. The contact counts
(the Jacobi mean of ``apply_pair_sums``) go up by one for the particle and for each corner, as the
Simulator's do.

Derivative (what the tape differentiates): inside one closest-point region the weights are smooth
functions of the four positions and are differentiated as written (the closest point's derivative
on a face, an edge or at a corner); where the closest point crosses from one region to another the
closest point is continuous and the derivative is the region's taken (one-sided). The switch
``distance < h`` itself passes no gradient: at the switch the push is zero (depth 0), but the
removed approach speed is not, so a contact that starts or ends inside a finite difference makes the
loss kinked there. Friction's min and max differentiate the branch taken; the degenerate branches
(distance below 1e-9: the normal of the triangle's plane) as written; the counts pass none.
"""

import warp as wp

from .colliders import tangential_part
from .self_contact import friction_change
from .triangle_contact import outside_grown_box

__all__ = ["closest_weights", "self_contact_triangles"]


@wp.func
def closest_weights(p: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3):
    """Barycentric weights (of a, b, c) of the point of triangle abc closest to p: the same numbers as
    ``triangle_contact.closest_on_triangle`` (Ericson 5.1.5), written with one return for its adjoint."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = wp.dot(ab, ap)
    d2 = wp.dot(ac, ap)
    bp = p - b
    d3 = wp.dot(ab, bp)
    d4 = wp.dot(ac, bp)
    cp = p - c
    d5 = wp.dot(ab, cp)
    d6 = wp.dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    weights = wp.vec3(1.0, 0.0, 0.0)  # corner a, and a degenerate triangle's first vertex
    if d1 <= 0.0 and d2 <= 0.0:
        weights = wp.vec3(1.0, 0.0, 0.0)
    elif d3 >= 0.0 and d4 <= d3:
        weights = wp.vec3(0.0, 1.0, 0.0)
    elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        weights = wp.vec3(1.0 - t, t, 0.0)
    elif d6 >= 0.0 and d5 <= d6:
        weights = wp.vec3(0.0, 0.0, 1.0)
    elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        weights = wp.vec3(1.0 - t, 0.0, t)
    elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        weights = wp.vec3(0.0, 1.0 - t, t)
    else:
        denominator = va + vb + vc
        if denominator > 0.0:
            wb = vb / denominator
            wc = vc / denominator
            weights = wp.vec3(1.0 - wb - wc, wb, wc)
    return weights


@wp.kernel
def self_contact_triangles(
    # Model: candidates (particle, corner a, corner b, corner c) of one world: the particle no corner and
    # at least the exclusion distance from every corner at rest
    candidates: wp.array(dtype=wp.vec4i),
    thickness: float,
    friction: float,
    # State in:
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    # In:
    inv_mass: wp.array(dtype=float),
    dt: float,
    # Out: the pass's sums (the particle pairs' launch adds into them too)
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
):
    """One candidate: if the particle is closer than ``thickness`` [m] to the triangle, its share and the
    corners' shares of the separation [m] and velocity change [m/s] added to the sums (atomic adds)."""
    s = wp.tid()
    candidate = candidates[s]
    p = candidate[0]
    a = candidate[1]
    b = candidate[2]
    c = candidate[3]
    xp = x[p]
    xa = x[a]
    xb = x[b]
    xc = x[c]
    h = thickness
    if not outside_grown_box(xp, xa, xb, xc, h):
        weights = closest_weights(xp, xa, xb, xc)
        closest = weights[0] * xa + weights[1] * xb + weights[2] * xc
        offset = xp - closest
        distance = wp.length(offset)
        w_p = inv_mass[p]
        w_a = inv_mass[a]
        w_b = inv_mass[b]
        w_c = inv_mass[c]
        total = w_p + weights[0] * weights[0] * w_a + weights[1] * weights[1] * w_b + weights[2] * weights[2] * w_c
        if distance < h and total != 0.0:
            n = wp.vec3(0.0)
            if distance > 1.0e-9:
                n = offset / distance
            else:
                n = wp.normalize(wp.cross(xb - xa, xc - xa))
            depth = h - distance
            v_triangle = weights[0] * v[a] + weights[1] * v[b] + weights[2] * v[c]
            change = friction_change(v[p] - v_triangle, n, depth, dt, friction) / total
            push = (depth / total) * n + tangential_part(change, n) * dt
            wp.atomic_add(dx, p, w_p * push)
            wp.atomic_add(dv, p, w_p * change)
            wp.atomic_add(count, p, 1.0)
            share_a = w_a * weights[0]
            share_b = w_b * weights[1]
            share_c = w_c * weights[2]
            wp.atomic_add(dx, a, -(share_a * push))
            wp.atomic_add(dv, a, -(share_a * change))
            wp.atomic_add(count, a, 1.0)
            wp.atomic_add(dx, b, -(share_b * push))
            wp.atomic_add(dv, b, -(share_b * change))
            wp.atomic_add(count, b, 1.0)
            wp.atomic_add(dx, c, -(share_c * push))
            wp.atomic_add(dv, c, -(share_c * change))
            wp.atomic_add(count, c, 1.0)
