"""Inverse kinematics for a batch of arms at once: each thread walks one arm of one world along a straight
tool path, keeping the tool pointing along a given axis (the environments' "gripper" action).

The chain is ``kinematics.Chain`` (one arm model shared by every thread; ``bases`` gives each arm
its own base pose). Thread ``b`` is world ``b // arms``, arm ``b % arms``. It solves the damped
least squares of ``kinematics`` at ``frames`` waypoints evenly spaced from ``start[b]`` to
``goal[b]``, each from the previous waypoint's solution, on 5 rows: the tool tip's position (3)
and the two components of the tool axis' misalignment across the wanted ``axis`` (the turn about
``axis`` is left free, so a 5-joint RV-M1 can point straight down anywhere it reaches). A waypoint
no iteration reaches keeps the closest joint vector found (the arm stops as near as it gets:
clamped), and the thread carries on from there. Float64 throughout, as ``kinematics``.
"""

from __future__ import annotations

import warp as wp

from .kinematics import Chain, Settings, damped_step, mat6xn, pose_and_jacobian, vec6, vecn
from .launch import launch

wp.set_module_options({"enable_backward": False})

__all__ = ["track_tool_paths", "track_tool_paths_launch"]


@wp.func
def pointing_error(end: wp.mat44d, axis: wp.vec3d):
    """Rotation vector [rad] turning the tool's z axis (column 2 of ``end``) onto the unit ``axis``."""
    tool_axis = wp.vec3d(end[0, 2], end[1, 2], end[2, 2])
    turn = wp.cross(tool_axis, axis)
    sine = wp.length(turn)
    cosine = wp.dot(tool_axis, axis)
    angle = wp.atan2(sine, cosine)
    if sine < wp.float64(1.0e-12):
        if cosine > wp.float64(0.0):
            return wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
        # Pointing exactly away: any axis across ``axis`` turns it back; pick one.
        other = wp.vec3d(wp.float64(1.0), wp.float64(0.0), wp.float64(0.0))
        if wp.abs(axis[0]) > wp.float64(0.9):
            other = wp.vec3d(wp.float64(0.0), wp.float64(1.0), wp.float64(0.0))
        return angle * wp.normalize(wp.cross(axis, other))
    return turn * (angle / sine)


@wp.kernel
def track_tool_paths(
    # Model:
    chain: Chain,
    settings: Settings,
    bases: wp.array(dtype=wp.mat44d),
    # In:
    q_start: wp.array2d(dtype=wp.float64),
    restarts: wp.array2d(dtype=wp.float64),
    start: wp.array(dtype=wp.vec3d),
    goal: wp.array(dtype=wp.vec3d),
    axis: wp.vec3d,
    across_u: wp.vec3d,
    across_v: wp.vec3d,
    # Out:
    q_out: wp.array2d(dtype=wp.float64),
    tips: wp.array2d(dtype=wp.vec3d),
    errors: wp.array(dtype=wp.float64),
    reached: wp.array(dtype=wp.int32),
):
    """Thread b: IK at the waypoints start[b] + (goal[b] - start[b]) (f + 1) / F, f < F = tips.shape[1],
    from q_start[b] (then, at a waypoint that fails, from each row of ``restarts``: none while tracking).
    ``across_u``, ``across_v``: unit vectors across ``axis``. Writes the last joint vector q_out[b], the
    tool tip [m] after each waypoint tips[b, f], the largest tip-to-waypoint distance [m] errors[b], and
    reached[b] = 1 if every waypoint was met within the tolerances (else 0: the arm stopped short)."""
    b = wp.tid()
    arm = b % bases.shape[0]
    local = chain
    local.base = bases[arm]
    dof = chain.dof
    frames = tips.shape[1]
    previous = vecn()
    for k in range(dof):
        previous[k] = wp.clamp(q_start[b, k], chain.lower[k], chain.upper[k])
    worst = wp.float64(0.0)
    all_met = int(1)
    for f in range(frames):
        fraction = wp.float64(f + 1) / wp.float64(frames)
        target = start[b] + (goal[b] - start[b]) * fraction
        best_cost = wp.float64(1.0e300)
        best = previous
        best_tip = target
        best_position = wp.float64(0.0)
        met = int(0)
        for attempt in range(restarts.shape[0] + 1):
            q = previous
            if attempt > 0:
                for k in range(dof):
                    q[k] = restarts[attempt - 1, k]
            for _iteration in range(settings.iterations):
                end, jac = pose_and_jacobian(local, q)
                tip = wp.vec3d(end[0, 3], end[1, 3], end[2, 3])
                position_error = target - tip
                turn = pointing_error(end, axis)
                p_err = wp.length(position_error)
                r_err = wp.length(turn)
                if p_err + r_err < best_cost:
                    best_cost = p_err + r_err
                    best = q
                    best_tip = tip
                    best_position = p_err
                if p_err <= settings.position_tolerance and r_err <= settings.rotation_tolerance:
                    best = q
                    best_tip = tip
                    best_position = p_err
                    met = 1
                    break
                # Rows 3, 4: the angular velocity's components across ``axis`` (the turn about it is free).
                rows = mat6xn()
                error = vec6()
                for i in range(3):
                    error[i] = position_error[i]
                    for k in range(dof):
                        rows[i, k] = jac[i, k]
                error[3] = wp.dot(across_u, turn)
                error[4] = wp.dot(across_v, turn)
                for k in range(dof):
                    angular = wp.vec3d(jac[3, k], jac[4, k], jac[5, k])
                    rows[3, k] = wp.dot(across_u, angular)
                    rows[4, k] = wp.dot(across_v, angular)
                size = wp.sqrt(p_err * p_err + error[3] * error[3] + error[4] * error[4])
                lam = settings.damping * wp.min(wp.float64(1.0), wp.float64(10.0) * size)
                step = damped_step(rows, error, 5, dof, lam + wp.float64(1.0e-6))
                length = wp.length(step)
                if length > wp.float64(0.5):
                    step = step * (wp.float64(0.5) / length)
                for k in range(dof):
                    q[k] = wp.clamp(q[k] + step[k], chain.lower[k], chain.upper[k])
            if met != 0:
                break
        if met == 0:
            all_met = 0
        previous = best
        tips[b, f] = best_tip
        worst = wp.max(worst, best_position)
    for k in range(dof):
        q_out[b, k] = previous[k]
    errors[b] = worst
    reached[b] = all_met


def track_tool_paths_launch(chain: Chain, settings: Settings, bases: wp.array, q_start: wp.array, restarts: wp.array,
                            start: wp.array, goal: wp.array, axis: wp.vec3d, across_u: wp.vec3d, across_v: wp.vec3d,
                            q_out: wp.array, tips: wp.array, errors: wp.array, reached: wp.array, *,
                            record: bool = False):
    """One launch of ``track_tool_paths`` over every (world, arm) of ``q_start``'s rows."""
    return launch(track_tool_paths, q_start.shape[0],
                  [chain, settings, bases, q_start, restarts, start, goal, axis, across_u, across_v],
                  [q_out, tips, errors, reached], q_start.device, record)
