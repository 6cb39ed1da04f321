"""The reverse of ``diff_fused.run_serial``, written by hand: a segment's steps walked backward in one launch.

Warp's generated adjoint of a looped step replays each loop's forward inside the adjoint; this one
reads what the forward kept (``diff_fused``'s rows and sweep log) and, per step from the last,
differentiates ``correct_velocities``, the strain limiter's sweeps (the logged moves from the
last, each Provot's move of one spring from the vector between its ends, adjoints updated in
place: no two springs of a colour share a particle; a visit that moved nothing passes its adjoint
through, so only the moves made are revisited), the Euler update with the ground, and the spring
forces (from each spring's inverse length and extension as the forward computed them, kept in its
``geometry`` rows: no square root or division again; each coefficient's gradient summed in a
local while consecutive springs share it). Without the kept rows (``keep`` 0) each step is run
forward again into a scratch first.

The derivative is the branch taken, as ``diff_step``'s tape (Warp differentiates the executed
code): a spring the limiter shortened differentiates Provot's move for the current active set,
an unshortened one passes its inputs through; at the ground, d z / d z_before = 0 and
d z / d floor = 1, sliding friction differentiates ``1 - mu |v_n| / |v_t|``, a sticking
particle passes no gradient, a frictionless one its tangential velocity.

Adjoint scratch rows (``adjoint``, (5, N)): 0 x and 1 v (the State's adjoint: a step's end on
entry, its start on return), 2 the forces' (and, in between, the predicted positions' share from
the velocity correction), 3 the limiter's (in place over the sweeps), 4 the predicted velocities'.
Gradients are added into the ``Out`` arrays (each a parameter's or derived array's ``.grad``).
"""

import warp as wp

from .diff_fused import ROWS_FREE, ROWS_LIMITED, SweepLog, step_rows

__all__ = ["add_start_adjoint", "ground_contact_adjoint", "provot_move_adjoint", "reverse_serial", "step_adjoint"]

wp.set_module_options({"enable_backward": False})


@wp.func
def ground_contact_adjoint(x: wp.vec3, v: wp.vec3, floor: float, friction: float, adj_x: wp.vec3, adj_v: wp.vec3):
    """The adjoint of ``diff_step.ground_contact(x, v, floor, friction)``: (adj x, adj v, adj floor, adj friction)."""
    ax = adj_x
    av = adj_v
    a_floor = float(0.0)
    a_friction = float(0.0)
    if x[2] < floor:
        ax = wp.vec3(adj_x[0], adj_x[1], 0.0)
        a_floor = adj_x[2]
        if v[2] < 0.0:
            tangential = wp.vec3(v[0], v[1], 0.0)
            tangential_speed = wp.length(tangential)
            speed_loss = -friction * v[2]
            if speed_loss == 0.0:
                av = wp.vec3(adj_v[0], adj_v[1], 0.0)
            elif tangential_speed <= speed_loss:
                av = wp.vec3(0.0)
            else:
                # v_out = t (1 - speed_loss / |t|)
                a_scale = wp.dot(adj_v, tangential)
                a_t = adj_v * (1.0 - speed_loss / tangential_speed)
                a_loss = -a_scale / tangential_speed
                a_speed = a_scale * speed_loss / (tangential_speed * tangential_speed)
                a_t = a_t + tangential * (a_speed / tangential_speed)
                av = wp.vec3(a_t[0], a_t[1], -friction * a_loss)
                a_friction = -v[2] * a_loss
    return ax, av, a_floor, a_friction


@wp.func
def provot_move_adjoint(
    limit_rest_length: wp.array(dtype=float),
    inv_mass: wp.array(dtype=float),
    max_stretch: float,
    s: int,
    i: int,
    j: int,
    d: wp.vec3,
    adj_i: wp.vec3,
    adj_j: wp.vec3,
):
    """The adjoint of Provot's move of limit spring s = (i, j), made with ends d = x_j - x_i apart (longer than
    its limit, some end free; ``diff_fused``'s): (adj x_i, adj x_j, adj inv_mass[i], adj inv_mass[j])."""
    wi = inv_mass[i]
    wj = inv_mass[j]
    w_sum = wi + wj
    length = wp.length(d)
    limit = max_stretch * limit_rest_length[s]
    scale = (length - limit) / (length * w_sum)
    correction = d * scale
    # out_i = x_i + correction wi, out_j = x_j - correction wj
    a_correction = adj_i * wi - adj_j * wj
    a_scale = wp.dot(a_correction, d)
    # scale = (L - limit) / (L w_sum): d/dL = limit / (L^2 w_sum), d/dw_sum = -scale / w_sum
    a_length = a_scale * limit / (length * length * w_sum)
    a_w_sum = -a_scale * scale / w_sum
    a_d = a_correction * scale + d * (a_length / length)
    return adj_i - a_d, adj_j + a_d, wp.dot(adj_i, correction) + a_w_sum, -wp.dot(adj_j, correction) + a_w_sum


@wp.func
def step_adjoint(
    world_particles: int,
    free: wp.array(dtype=int),
    gravity: wp.vec3,
    ground_enabled: int,
    spring_indices: wp.array(dtype=wp.vec2i),
    spring_rest_length: wp.array(dtype=float),
    spring_coefficient: wp.array(dtype=int),
    limit_indices: wp.array(dtype=wp.vec2i),
    limit_rest_length: wp.array(dtype=float),
    colour_starts: wp.array(dtype=int),
    colour_count: int,
    wind: wp.array(dtype=wp.vec3),
    stiffness: wp.array(dtype=float),
    damping: wp.array(dtype=float),
    inv_mass: wp.array(dtype=float),
    drag: wp.array(dtype=float),
    floor: wp.array(dtype=float),
    friction: wp.array(dtype=float),
    dt: float,
    inv_dt: float,
    max_stretch: float,
    iterations: int,
    source: wp.array2d(dtype=wp.vec3),
    x_row: int,
    v_row: int,
    rows: wp.array2d(dtype=wp.vec3),
    base: int,
    log: SweepLog,
    log_row: int,
    geometry: wp.array2d(dtype=wp.vec2),
    geometry_row: int,
    adjoint: wp.array2d(dtype=wp.vec3),
    stiffness_grad: wp.array(dtype=float),
    damping_grad: wp.array(dtype=float),
    inv_mass_grad: wp.array(dtype=float),
    drag_grad: wp.array(dtype=float),
    floor_grad: wp.array(dtype=float),
    friction_grad: wp.array(dtype=float),
    wind_grad: wp.array(dtype=wp.vec3),
):
    """The adjoint of ``diff_fused.step_rows`` (same arguments, its rows filled): ``adjoint`` rows 0, 1 from the
    step's end State's adjoint to its start's; parameter gradients added."""
    count = rows.shape[1]
    if iterations > 0:
        w = int(0)  # p's world, counted (no integer division per particle)
        world_end = world_particles
        p = int(0)
        while p < count:
            if p == world_end:
                w += 1
                world_end += world_particles
            a_x = adjoint[0, p]
            a_v = adjoint[1, p]
            a_predicted = wp.vec3(0.0)
            if free[p] != 0:
                if ground_enabled != 0:
                    x1 = rows[base + 3, p]
                    v1 = rows[base + 1, p] + (x1 - rows[base + 2, p]) * inv_dt
                    a_x, a_v, a_floor, a_friction = ground_contact_adjoint(x1, v1, floor[w], friction[w], a_x, a_v)
                    wp.atomic_add(floor_grad, w, a_floor)
                    wp.atomic_add(friction_grad, w, a_friction)
                a_x = a_x + a_v * inv_dt
                a_predicted = -a_v * inv_dt
            adjoint[3, p] = a_x
            adjoint[4, p] = a_v
            adjoint[2, p] = a_predicted
            p += 1
        # the logged moves from the last: a visit that moved nothing passes its adjoint through
        n = int(log.counts[log_row])
        while n > 0:
            n -= 1
            s = log.springs[log_row, n]
            ij = limit_indices[s]
            i = ij[0]
            j = ij[1]
            a_i, a_j, a_wi, a_wj = provot_move_adjoint(limit_rest_length, inv_mass, max_stretch, s, i, j,
                                                       log.moves[log_row, n], adjoint[3, i], adjoint[3, j])
            adjoint[3, i] = a_i
            adjoint[3, j] = a_j
            wp.atomic_add(inv_mass_grad, i, a_wi)
            wp.atomic_add(inv_mass_grad, j, a_wj)
        p = int(0)
        while p < count:
            adjoint[0, p] = adjoint[3, p] + adjoint[2, p]
            adjoint[1, p] = adjoint[4, p]
            p += 1
    # the Euler update and the ground: adjoint rows 0, 1 (after it) -> (before it), 2 the forces'
    w = int(0)  # p's world, counted (no integer division per particle)
    world_end = world_particles
    p = int(0)
    while p < count:
        if p == world_end:
            w += 1
            world_end += world_particles
        a_x = adjoint[0, p]
        a_v = adjoint[1, p]
        a_force = wp.vec3(0.0)
        if free[p] != 0:
            x0 = source[x_row, p]
            v0 = source[v_row, p]
            total = rows[base, p] + drag[p] * (wind[w] - v0)
            if ground_enabled != 0:
                v1 = v0 + (total * inv_mass[p] + gravity) * dt
                x1 = x0 + v1 * dt
                a_x, a_v, a_floor, a_friction = ground_contact_adjoint(x1, v1, floor[w], friction[w], a_x, a_v)
                wp.atomic_add(floor_grad, w, a_floor)
                wp.atomic_add(friction_grad, w, a_friction)
            a_v = a_v + a_x * dt
            a_acceleration = a_v * dt
            a_force = a_acceleration * inv_mass[p]
            wp.atomic_add(inv_mass_grad, p, wp.dot(a_acceleration, total))
            wp.atomic_add(drag_grad, p, wp.dot(a_force, wind[w] - v0))
            wp.atomic_add(wind_grad, w, a_force * drag[p])
            a_v = a_v - a_force * drag[p]
        else:
            a_v = wp.vec3(0.0)  # a pinned particle's velocity is its pin's (no gradient)
        adjoint[0, p] = a_x
        adjoint[1, p] = a_v
        adjoint[2, p] = a_force
        p += 1
    # the springs' adjoint from the forward's inverse lengths and extensions (geometry[geometry_row]); each
    # coefficient's gradient summed in a local while consecutive springs share it
    spring_count = spring_indices.shape[0]
    current = int(-1)
    k = float(0.0)
    d = float(0.0)
    a_k = float(0.0)
    a_d = float(0.0)
    s = int(0)
    xs = source[x_row]
    vs = source[v_row]
    a_xs = adjoint[0]
    a_vs = adjoint[1]
    a_fs = adjoint[2]
    kept_row = geometry[geometry_row]
    while s < spring_count:
        kept = kept_row[s]
        inverse = kept[0]  # 0: a spring too short for a force, whose terms below are all 0
        pair = spring_indices[s]
        a = pair[0]
        b = pair[1]
        c = spring_coefficient[s]
        if c != current:
            if current >= 0:
                stiffness_grad[current] = stiffness_grad[current] + a_k
                damping_grad[current] = damping_grad[current] + a_d
            current = c
            k = stiffness[c]
            d = damping[c]
            a_k = float(0.0)
            a_d = float(0.0)
        direction = (xs[b] - xs[a]) * inverse
        relative = vs[b] - vs[a]
        extension = kept[1]
        speed = wp.dot(relative, direction)
        magnitude = k * extension + d * speed
        # f = direction magnitude, added on a, subtracted on b
        a_f = a_fs[a] - a_fs[b]
        a_magnitude = wp.dot(a_f, direction)
        a_k += a_magnitude * extension
        a_d += a_magnitude * speed
        # d f / d v_rel = d dir dir^T; d f / d l = k dir dir^T + (magnitude / L) (I - dir dir^T)
        # + (d / L) dir rel^T (I - dir dir^T), transposed onto a_f and collected by vector:
        damped = d * a_magnitude
        a_relative = direction * damped
        along = a_magnitude * k - inverse * (magnitude * a_magnitude + damped * speed)
        a_l = a_f * (inverse * magnitude) + relative * (inverse * damped) + direction * along
        a_xs[b] = a_xs[b] + a_l
        a_xs[a] = a_xs[a] - a_l
        a_vs[b] = a_vs[b] + a_relative
        a_vs[a] = a_vs[a] - a_relative
        s += 1
    if current >= 0:
        stiffness_grad[current] = stiffness_grad[current] + a_k
        damping_grad[current] = damping_grad[current] + a_d


@wp.kernel
def reverse_serial(
    # Model:
    world_particles: int,
    free: wp.array(dtype=int),
    gravity: wp.vec3,
    ground_enabled: int,
    spring_indices: wp.array(dtype=wp.vec2i),
    spring_rest_length: wp.array(dtype=float),
    spring_coefficient: wp.array(dtype=int),
    limit_indices: wp.array(dtype=wp.vec2i),
    limit_rest_length: wp.array(dtype=float),
    colour_starts: wp.array(dtype=int),
    colour_count: int,
    # State in: diff_fused.run_serial's outputs for this segment (rows and log when kept, else states)
    rows: wp.array2d(dtype=wp.vec3),
    log: SweepLog,
    geometry: wp.array2d(dtype=wp.vec2),
    states: wp.array2d(dtype=wp.vec3),
    # Control:
    wind: wp.array(dtype=wp.vec3),
    pin_velocity: wp.array(dtype=wp.vec3),
    # In:
    stiffness: wp.array(dtype=float),
    damping: wp.array(dtype=float),
    inv_mass: wp.array(dtype=float),
    drag: wp.array(dtype=float),
    floor: wp.array(dtype=float),
    friction: wp.array(dtype=float),
    dt: float,
    inv_dt: float,
    max_stretch: float,
    iterations: int,
    first_step: int,
    steps: int,
    keep: int,
    loss_slot: wp.array(dtype=int),
    loss_adjoint: wp.array2d(dtype=wp.vec3),
    end_adjoint: wp.array2d(dtype=wp.vec3),
    # Scratch: a step's rows, log and spring geometry run again (when not kept); the adjoint rows (5, N)
    step_scratch: wp.array2d(dtype=wp.vec3),
    log_scratch: SweepLog,
    geometry_scratch: wp.array2d(dtype=wp.vec2),
    adjoint: wp.array2d(dtype=wp.vec3),
    # Out: the segment's first State's adjoint (x, v) (written), then gradients (added)
    start_adjoint: wp.array2d(dtype=wp.vec3),
    stiffness_grad: wp.array(dtype=float),
    damping_grad: wp.array(dtype=float),
    inv_mass_grad: wp.array(dtype=float),
    drag_grad: wp.array(dtype=float),
    floor_grad: wp.array(dtype=float),
    friction_grad: wp.array(dtype=float),
    wind_grad: wp.array(dtype=wp.vec3),
):
    """Steps ``first_step + steps`` down to ``first_step + 1`` (launch dim 1): from ``end_adjoint`` (the segment's
    last State's adjoint from later steps) and each step's loss adjoint (``loss_adjoint[loss_slot[t]]``)."""
    count = adjoint.shape[1]
    width = ROWS_FREE
    rx = 2
    rv = 1
    if iterations > 0:
        width = ROWS_LIMITED
        rx = 4
        rv = 5
    p = int(0)
    while p < count:
        adjoint[0, p] = end_adjoint[0, p]
        adjoint[1, p] = end_adjoint[1, p]
        p += 1
    m = int(steps)
    while m > 0:
        slot = loss_slot[first_step + m]
        if slot >= 0:
            p = int(0)
            while p < count:
                adjoint[0, p] = adjoint[0, p] + loss_adjoint[slot, p]
                p += 1
        if keep != 0:
            step_adjoint(world_particles, free, gravity, ground_enabled, spring_indices, spring_rest_length,
                         spring_coefficient, limit_indices, limit_rest_length, colour_starts, colour_count, wind,
                         stiffness, damping, inv_mass, drag, floor, friction, dt, inv_dt, max_stretch, iterations,
                         rows, (m - 1) * width + rx, (m - 1) * width + rv, rows, m * width, log, m, geometry, m,
                         adjoint, stiffness_grad, damping_grad, inv_mass_grad, drag_grad,
                         floor_grad, friction_grad, wind_grad)
        else:
            step_rows(world_particles, free, gravity, ground_enabled, spring_indices, spring_rest_length,
                      spring_coefficient, limit_indices, limit_rest_length, colour_starts, colour_count, wind,
                      pin_velocity, stiffness, damping, inv_mass, drag, floor, friction, dt, inv_dt, max_stretch,
                      iterations, states, 2 * (m - 1), 2 * (m - 1) + 1, step_scratch, 0, log_scratch, 0,
                      geometry_scratch, 0)
            step_adjoint(world_particles, free, gravity, ground_enabled, spring_indices, spring_rest_length,
                         spring_coefficient, limit_indices, limit_rest_length, colour_starts, colour_count, wind,
                         stiffness, damping, inv_mass, drag, floor, friction, dt, inv_dt, max_stretch, iterations,
                         states, 2 * (m - 1), 2 * (m - 1) + 1, step_scratch, 0, log_scratch, 0, geometry_scratch, 0,
                         adjoint, stiffness_grad, damping_grad, inv_mass_grad, drag_grad,
                         floor_grad, friction_grad, wind_grad)
        m -= 1
    p = int(0)
    while p < count:
        start_adjoint[0, p] = adjoint[0, p]
        start_adjoint[1, p] = adjoint[1, p]
        p += 1


@wp.kernel
def add_start_adjoint(
    # In: a segment's first State's adjoint (x, v), (2, N)
    start_adjoint: wp.array2d(dtype=wp.vec3),
    # Out: added into
    x_grad: wp.array(dtype=wp.vec3),
    v_grad: wp.array(dtype=wp.vec3),
):
    """x_grad += start_adjoint[0], v_grad += start_adjoint[1] (the run's first State, whose tape differentiates
    the initial positions and velocities)."""
    p = wp.tid()
    x_grad[p] = x_grad[p] + start_adjoint[0, p]
    v_grad[p] = v_grad[p] + start_adjoint[1, p]
