"""Inverse kinematics of a serial chain as a Warp kernel: damped least squares along a list of targets.

A chain is the host's ``KinematicChain`` in arrays: joint k's transform is ``pre[k] @ motion(q_k)
@ post[k]``, where ``motion`` rotates about (revolute) or slides along (prismatic) the unit
``axis[k]``. The kernel walks its targets in order, each solve starting from the previous
solution, so one launch follows a whole gripper path (about a hundred 5 mm samples) in compiled
code. Everything is float64: IK tolerances are 1e-4 m and 1e-3 rad on arms a metre long.
"""

from __future__ import annotations

import warp as wp

from .launch import launch

wp.set_module_options({"enable_backward": False})

MAX_DOF = 12  # joints per chain the kernel's fixed-size matrices hold

mat6xn = wp.types.matrix(shape=(6, MAX_DOF), dtype=wp.float64)
mat3xn = wp.types.matrix(shape=(3, MAX_DOF), dtype=wp.float64)
vecn = wp.types.vector(length=MAX_DOF, dtype=wp.float64)
vec6 = wp.types.vector(length=6, dtype=wp.float64)
mat66 = wp.types.matrix(shape=(6, 6), dtype=wp.float64)


@wp.struct
class Chain:
    """A kinematic chain: dof joints (pre, post: 4x4; axis: unit 3-vector; revolute: 1 or 0 for
    prismatic; lower, upper: limits [rad or m], +-inf where unlimited), the base pose and the tool
    transform (identity to solve for the flange)."""

    dof: int
    pre: wp.array(dtype=wp.mat44d)
    post: wp.array(dtype=wp.mat44d)
    axis: wp.array(dtype=wp.vec3d)
    revolute: wp.array(dtype=wp.int32)
    lower: wp.array(dtype=wp.float64)
    upper: wp.array(dtype=wp.float64)
    base: wp.mat44d
    tool: wp.mat44d


@wp.struct
class Settings:
    """Damped least squares: stop at position_tolerance [m] and rotation_tolerance [rad] (full_pose
    = 1: position and orientation; 0: position only), at most iterations per start; damping is the
    factor far from the target, shrinking with the error."""

    position_tolerance: wp.float64
    rotation_tolerance: wp.float64
    iterations: int
    damping: wp.float64
    full_pose: int


@wp.func
def rotation_about(axis: wp.vec3d, angle: wp.float64):
    """3x3 rotation by angle [rad] about the unit axis (Rodrigues)."""
    k = wp.mat33d(wp.float64(0.0), -axis[2], axis[1],
                  axis[2], wp.float64(0.0), -axis[0],
                  -axis[1], axis[0], wp.float64(0.0))
    return wp.identity(n=3, dtype=wp.float64) + wp.sin(angle) * k + (wp.float64(1.0) - wp.cos(angle)) * (k * k)


@wp.func
def joint_motion(axis: wp.vec3d, revolute: wp.int32, value: wp.float64):
    """The joint's 4x4 motion for joint value ``value``: a rotation about or a slide along axis."""
    motion = wp.identity(n=4, dtype=wp.float64)
    if revolute != 0:
        r = rotation_about(axis, value)
        for i in range(3):
            for j in range(3):
                motion[i, j] = r[i, j]
    else:
        for i in range(3):
            motion[i, 3] = axis[i] * value
    return motion


@wp.func
def rotation_part(pose: wp.mat44d):
    return wp.mat33d(pose[0, 0], pose[0, 1], pose[0, 2], pose[1, 0], pose[1, 1], pose[1, 2],
                     pose[2, 0], pose[2, 1], pose[2, 2])


@wp.func
def rotation_error(current: wp.mat33d, target: wp.mat33d):
    """Axis-angle vector [rad] of the rotation taking current to target, in the world frame."""
    r = target * wp.transpose(current)
    cosine = wp.clamp((r[0, 0] + r[1, 1] + r[2, 2] - wp.float64(1.0)) * wp.float64(0.5),
                      wp.float64(-1.0), wp.float64(1.0))
    angle = wp.acos(cosine)
    axis = wp.vec3d(r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1])
    if angle < wp.float64(1.0e-9):
        return wp.float64(0.5) * axis
    if wp.float64(3.141592653589793) - angle < wp.float64(1.0e-6):
        # Half a turn: (r + I) / 2 = n n^T; its largest diagonal's column is the axis, up to sign.
        best = int(0)
        for i in range(1, 3):
            if r[i, i] > r[best, best]:
                best = i
        column = wp.vec3d(r[0, best] + r[best, 0], r[1, best] + r[best, 1], r[2, best] + r[best, 2])
        column[best] = column[best] * wp.float64(0.5) + wp.float64(1.0)
        return angle * wp.normalize(column)
    return angle * axis / (wp.float64(2.0) * wp.sin(angle))


@wp.func
def pose_and_jacobian(chain: Chain, q: vecn):
    """The tool's world pose (4x4) for joint vector q, and the geometric Jacobian of the tool point
    (rows 0-2 linear, 3-5 angular velocity), from one pass over the joints."""
    axes = mat3xn()
    origins = mat3xn()
    pose = chain.base
    for k in range(chain.dof):
        moving = pose * chain.pre[k]  # the frame joint k moves in
        axis = rotation_part(moving) * chain.axis[k]
        for i in range(3):
            axes[i, k] = axis[i]
            origins[i, k] = moving[i, 3]
        pose = moving * joint_motion(chain.axis[k], chain.revolute[k], q[k]) * chain.post[k]
    end = pose * chain.tool
    point = wp.vec3d(end[0, 3], end[1, 3], end[2, 3])
    jac = mat6xn()
    for k in range(chain.dof):
        axis = wp.vec3d(axes[0, k], axes[1, k], axes[2, k])
        if chain.revolute[k] != 0:
            linear = wp.cross(axis, point - wp.vec3d(origins[0, k], origins[1, k], origins[2, k]))
            for i in range(3):
                jac[i, k] = linear[i]
                jac[3 + i, k] = axis[i]
        else:
            for i in range(3):
                jac[i, k] = axis[i]
    return end, jac


@wp.func
def damped_step(jac: mat6xn, error: vec6, rows: int, dof: int, lam: wp.float64):
    """J^T (J J^T + lam^2 I)^-1 error over the first ``rows`` rows (3 or 6), by Cholesky."""
    a = mat66()
    for i in range(rows):
        for j in range(rows):
            total = wp.float64(0.0)
            for k in range(dof):
                total += jac[i, k] * jac[j, k]
            a[i, j] = total
        a[i, i] = a[i, i] + lam * lam
    # a = L L^T in place (lower triangle), then solve L L^T y = error.
    for j in range(rows):
        diagonal = a[j, j]
        for k in range(j):
            diagonal -= a[j, k] * a[j, k]
        a[j, j] = wp.sqrt(diagonal)
        for i in range(j + 1, rows):
            total = a[i, j]
            for k in range(j):
                total -= a[i, k] * a[j, k]
            a[i, j] = total / a[j, j]
    y = vec6()
    for i in range(rows):
        total = error[i]
        for k in range(i):
            total -= a[i, k] * y[k]
        y[i] = total / a[i, i]
    for ii in range(rows):
        i = rows - 1 - ii
        total = y[i]
        for k in range(i + 1, rows):
            total -= a[k, i] * y[k]
        y[i] = total / a[i, i]
    step = vecn()
    for k in range(dof):
        total = wp.float64(0.0)
        for i in range(rows):
            total += jac[i, k] * y[i]
        step[k] = total
    return step


@wp.kernel
def follow_targets(
    # Model:
    chain: Chain,
    settings: Settings,
    # In:
    q_start: wp.array(dtype=wp.float64),
    restarts: wp.array2d(dtype=wp.float64),
    positions: wp.array(dtype=wp.vec3d),
    rotation: wp.mat33d,
    # Out:
    q_out: wp.array2d(dtype=wp.float64),
    failed_at: wp.array(dtype=wp.int32),
    best_errors: wp.array(dtype=wp.float64),
    best_q: wp.array(dtype=wp.float64),
):
    """Solve IK for positions[s] (with the tool's orientation ``rotation`` when settings.full_pose),
    s = 0, 1, ... in order, each from the previous solution (the first from q_start), then from each
    row of ``restarts``. Writes q_out[s]; on the first target no start reaches, stops and writes its
    index to failed_at[0], the best (position, rotation) errors and that best joint vector.
    """
    dof = chain.dof
    rows = int(3)
    if settings.full_pose != 0:
        rows = 6
    previous = vecn()
    for k in range(dof):
        previous[k] = wp.clamp(q_start[k], chain.lower[k], chain.upper[k])
    failed_at[0] = -1
    for s in range(positions.shape[0]):
        goal = positions[s]
        best_position = wp.float64(1.0e300)
        best_rotation = wp.float64(1.0e300)
        best = previous
        solved = int(0)
        for start in range(restarts.shape[0] + 1):
            q = previous
            if start > 0:
                for k in range(dof):
                    q[k] = restarts[start - 1, k]
            for _iteration in range(settings.iterations):
                end, jac = pose_and_jacobian(chain, q)
                point = wp.vec3d(end[0, 3], end[1, 3], end[2, 3])
                position_error = goal - point
                error = vec6()
                for i in range(3):
                    error[i] = position_error[i]
                p_err = wp.length(position_error)
                r_err = wp.float64(0.0)
                if rows == 6:
                    angular = rotation_error(rotation_part(end), rotation)
                    for i in range(3):
                        error[3 + i] = angular[i]
                    r_err = wp.length(angular)
                if p_err + r_err < best_position + best_rotation:
                    best_position = p_err
                    best_rotation = r_err
                    best = q
                if p_err <= settings.position_tolerance and r_err <= settings.rotation_tolerance:
                    solved = 1
                    break
                # damping shrinks with the error (Gauss-Newton near the solution); steps are capped so a
                # near-singular Jacobian cannot throw the arm across its range
                lam = settings.damping * wp.min(wp.float64(1.0), wp.float64(10.0) * wp.length(error))
                step = damped_step(jac, error, rows, dof, lam + wp.float64(1.0e-6))
                size = wp.length(step)
                if size > wp.float64(0.5):
                    step = step * (wp.float64(0.5) / size)
                for k in range(dof):
                    q[k] = wp.clamp(q[k] + step[k], chain.lower[k], chain.upper[k])
            if solved != 0:
                previous = q
                break
        if solved == 0:
            failed_at[0] = s
            best_errors[0] = best_position
            best_errors[1] = best_rotation
            for k in range(dof):
                best_q[k] = best[k]
            return
        for k in range(dof):
            q_out[s, k] = previous[k]


def follow_target_path(chain: Chain, settings: Settings, q_start: wp.array, restarts: wp.array,
                       positions: wp.array, rotation: wp.mat33d, q_out: wp.array, failed_at: wp.array,
                       best_errors: wp.array, best_q: wp.array, *, record: bool = False):
    """Solve IK along ``positions`` in one thread (``follow_targets``); nothing for an empty path."""
    return launch(follow_targets, min(positions.shape[0], 1), [chain, settings, q_start, restarts, positions, rotation],
                  [q_out, failed_at, best_errors, best_q], positions.device, record)
