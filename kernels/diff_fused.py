"""A differentiable run's forward on the CPU: every step of a segment in one launch, its rows kept for the reverse.

On the CPU a small cloth's gradient is launch-bound: ``diff_step``'s four launches per step, each
with its adjoint on a tape, cost more in Python than in arithmetic. ``run_serial`` runs a whole
segment of steps in one thread; each step (``step_rows``) is ``spring_forces``,
``integrate_particles``, the strain limiter's sweeps and ``correct_velocities`` with ``diff_step``'s
arithmetic in the same order (spring forces summed in spring order, as the per-spring kernel's
threads run on the CPU; each sweep visits its colour's springs in order, moving both ends), so
positions and velocities are the four launches' to the bit. The sweeps run in place (no two
springs of a colour share a particle, so a spring reads what the previous sweep wrote), and each
move that shortens a spring is logged (``SweepLog``: the spring and the vector between its ends
before the move, all that Provot's move depends on besides the masses): what ``diff_reverse``
needs to differentiate the sweeps without running them again. A visit that moves nothing passes
its adjoint through unchanged, so it is neither logged nor revisited.

A step's rows (``ROWS_LIMITED`` with strain limiting, ``ROWS_FREE`` without), at ``base``:
0 spring forces [N], 1 v and 2 x after the Euler update, then with strain limiting 3 x after the
sweeps, 4 x and 5 v at the step's end; without it the step ends at rows 2 (x) and 1 (v).
A step's log row holds at most ``iterations * M`` moves (M limit springs); only the moves made
are written (memory pages never written are never touched). A step's geometry row holds each
spring's inverse length (0: shorter than ``SPRING_MIN_LENGTH``, no force) and extension [m], as the
spring forces computed them: the reverse reads them instead of a square root and a division again.
"""

import warp as wp

from .diff_step import SPRING_MIN_LENGTH, ground_contact

__all__ = ["ROWS_FREE", "ROWS_LIMITED", "SweepLog", "run_serial", "step_rows"]

wp.set_module_options({"enable_backward": False})  # differentiated by hand (diff_reverse.py)

ROWS_LIMITED = 6
ROWS_FREE = 3


@wp.struct
class SweepLog:
    """The strain limiter's moves of each step (row r: a step), in the order made: the vector between the ends
    x_j - x_i before the move and the limit spring s = (i, j), for the moves that shortened a spring only."""

    moves: wp.array2d(dtype=wp.vec3)
    springs: wp.array2d(dtype=int)
    counts: wp.array(dtype=int)


@wp.func
def step_rows(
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
    pin_velocity: wp.array(dtype=wp.vec3),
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
):
    """One step from ``source[x_row]``, ``source[v_row]`` into ``rows[base ...]`` (the module's layout), sweeps
    logged in ``log[log_row]``, each spring's (inverse length, extension) in ``geometry[geometry_row]``;
    ``iterations`` 0: no strain limiting."""
    count = rows.shape[1]
    p = int(0)
    while p < count:
        rows[base, p] = wp.vec3(0.0)
        p += 1
    xs = source[x_row]
    vs = source[v_row]
    force = rows[base]
    s = int(0)
    spring_count = spring_indices.shape[0]
    current = int(-1)
    spring_k = float(0.0)
    spring_d = float(0.0)
    while s < spring_count:
        pair = spring_indices[s]
        a = pair[0]
        b = pair[1]
        c = spring_coefficient[s]
        if c != current:
            current = c
            spring_k = stiffness[c]
            spring_d = damping[c]
        l = xs[b] - xs[a]
        length = wp.length(l)
        inverse = float(0.0)  # 0: too short, no force
        extension = float(0.0)
        if length >= SPRING_MIN_LENGTH:
            inverse = 1.0 / length
            extension = length - spring_rest_length[s]
        geometry[geometry_row, s] = wp.vec2(inverse, extension)
        # a spring too short adds a zero force (inverse and extension 0): cheaper than a branch around the sums
        direction = l * inverse
        magnitude = spring_k * extension + spring_d * wp.dot(vs[b] - vs[a], direction)
        f = direction * magnitude
        force[a] = force[a] + f
        force[b] = force[b] - f
        s += 1
    w = int(0)  # p's world, counted (no integer division per particle)
    world_end = world_particles
    p = int(0)
    while p < count:
        if p == world_end:
            w += 1
            world_end += world_particles
        x0 = source[x_row, p]
        v0 = source[v_row, p]
        if free[p] == 0:
            velocity = pin_velocity[p]
            rows[base + 2, p] = x0 + velocity * dt
            rows[base + 1, p] = velocity
        else:
            total = rows[base, p] + drag[p] * (wind[w] - v0)
            v1 = v0 + (total * inv_mass[p] + gravity) * dt
            x1 = x0 + v1 * dt
            if ground_enabled != 0:
                x1, v1 = ground_contact(x1, v1, floor[w], friction[w])
            rows[base + 2, p] = x1
            rows[base + 1, p] = v1
        p += 1
    if iterations > 0:
        limited = base + 3
        p = int(0)
        while p < count:
            rows[limited, p] = rows[base + 2, p]
            p += 1
        moves = int(0)
        k = int(0)
        while k < iterations * colour_count:
            colour = k % colour_count
            s = int(colour_starts[colour])
            while s < colour_starts[colour + 1]:
                ij = limit_indices[s]
                i = ij[0]
                j = ij[1]
                xi = rows[limited, i]
                xj = rows[limited, j]
                # Provot's move (diff_step.provot_position's arithmetic for each end, computed once)
                wi = inv_mass[i]
                wj = inv_mass[j]
                w_sum = wi + wj
                d = xj - xi
                length = wp.length(d)
                limit = max_stretch * limit_rest_length[s]
                if w_sum != 0.0 and length > limit:
                    correction = d * ((length - limit) / (length * w_sum))
                    rows[limited, i] = xi + correction * wi
                    rows[limited, j] = xj - correction * wj
                    log.moves[log_row, moves] = d
                    log.springs[log_row, moves] = s
                    moves += 1
                s += 1
            k += 1
        log.counts[log_row] = moves
        w = int(0)  # p's world, counted (no integer division per particle)
        world_end = world_particles
        p = int(0)
        while p < count:
            if p == world_end:
                w += 1
                world_end += world_particles
            x1 = rows[limited, p]
            v1 = rows[base + 1, p]
            if free[p] != 0:
                v1 = v1 + (x1 - rows[base + 2, p]) * inv_dt
                if ground_enabled != 0:
                    x1, v1 = ground_contact(x1, v1, floor[w], friction[w])
            rows[base + 4, p] = x1
            rows[base + 5, p] = v1
            p += 1


@wp.kernel
def run_serial(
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
    # State in: the segment's first State
    x_start: wp.array(dtype=wp.vec3),
    v_start: wp.array(dtype=wp.vec3),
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
    state_every: int,
    loss_slot: wp.array(dtype=int),
    # Scratch: one step's rows, log and spring geometry (when not keeping)
    step_scratch: wp.array2d(dtype=wp.vec3),
    log_scratch: SweepLog,
    geometry_scratch: wp.array2d(dtype=wp.vec2),
    # State out: keep: (steps + 1) steps' rows (slot 0: the first State in its x, v rows), logs and spring
    # geometry (row m: step m's); states: (x, v) of every state_every-th step from the start as rows 2 m, 2 m + 1
    # (when not keeping)
    rows: wp.array2d(dtype=wp.vec3),
    log: SweepLog,
    geometry: wp.array2d(dtype=wp.vec2),
    states: wp.array2d(dtype=wp.vec3),
    # Out: the positions of each step t with loss_slot[t] >= 0, as that row
    loss_positions: wp.array2d(dtype=wp.vec3),
):
    """Steps ``first_step + 1 .. first_step + steps`` from (x_start, v_start) in one thread (launch dim 1)."""
    count = x_start.shape[0]
    width = ROWS_FREE
    rx = 2
    rv = 1
    if iterations > 0:
        width = ROWS_LIMITED
        rx = 4
        rv = 5
    p = int(0)
    while p < count:
        if keep != 0:
            rows[rx, p] = x_start[p]
            rows[rv, p] = v_start[p]
        else:
            states[0, p] = x_start[p]
            states[1, p] = v_start[p]
        p += 1
    m = int(1)
    while m < steps + 1:
        if keep != 0:
            step_rows(world_particles, free, gravity, ground_enabled, spring_indices, spring_rest_length,
                      spring_coefficient, limit_indices, limit_rest_length, colour_starts, colour_count, wind,
                      pin_velocity, stiffness, damping, inv_mass, drag, floor, friction, dt, inv_dt, max_stretch,
                      iterations, rows, (m - 1) * width + rx, (m - 1) * width + rv, rows, m * width, log, m,
                      geometry, m)
        else:
            # the previous State: the start's copy for the first step, else the scratch's other step
            if m == 1:
                step_rows(world_particles, free, gravity, ground_enabled, spring_indices, spring_rest_length,
                          spring_coefficient, limit_indices, limit_rest_length, colour_starts, colour_count, wind,
                          pin_velocity, stiffness, damping, inv_mass, drag, floor, friction, dt, inv_dt,
                          max_stretch, iterations, states, 0, 1, step_scratch, 0, log_scratch, 0, geometry_scratch, 0)
            else:
                previous = (m % 2) * width
                step_rows(world_particles, free, gravity, ground_enabled, spring_indices, spring_rest_length,
                          spring_coefficient, limit_indices, limit_rest_length, colour_starts, colour_count, wind,
                          pin_velocity, stiffness, damping, inv_mass, drag, floor, friction, dt, inv_dt,
                          max_stretch, iterations, step_scratch, previous + rx, previous + rv, step_scratch,
                          ((m + 1) % 2) * width, log_scratch, 0, geometry_scratch, 0)
        end = m * width
        scratch_end = ((m + 1) % 2) * width
        slot = loss_slot[first_step + m]
        p = int(0)
        if keep != 0 and slot < 0:
            p = count  # nothing to copy out of this step
        while p < count:
            x = wp.vec3(0.0)
            v = wp.vec3(0.0)
            if keep != 0:
                x = rows[end + rx, p]
                v = rows[end + rv, p]
            else:
                x = step_scratch[scratch_end + rx, p]
                v = step_scratch[scratch_end + rv, p]
                if m % state_every == 0:
                    states[2 * (m / state_every), p] = x
                    states[2 * (m / state_every) + 1, p] = v
            if slot >= 0:
                loss_positions[slot, p] = x
            p += 1
        m += 1
