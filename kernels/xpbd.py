"""XPBD (Macklin, Mueller and Chentanez 2016) on the Hooke springs: compliant distance constraints.

Each spring of stiffness k and damping kd is a constraint C = |x_i - x_j| - l0 with compliance
1/k and XPBD's damping; springs are solved colour by colour (Gauss-Seidel), so a colour is one
race-free launch. External forces move the prediction: gravity explicitly, air drag towards the
wind implicitly (at the predicted velocity, so no drag or step can make it diverge); the
velocity is the position change over dt. With enough iterations a spring's static extension is
Hooke's; with few, the cloth is softer than k says (the solver's honest price, measured in tests).
"""

import warp as wp

from .launch import launch
from .particles import ControlInputs, ParticleModel, apply_ground, move_pinned

wp.set_module_options({"enable_backward": False})


@wp.kernel
def xpbd_predict(
    # Model:
    particles: ParticleModel,
    # State in:
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In:
    dt: float,
    # State out:
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """Predict positions from the external forces; pinned particles move with their pin velocity."""
    p = wp.tid()
    x0 = x_in[p]
    v0 = v_in[p]
    w = control.inv_mass[p]
    if w == 0.0:
        x1, v1 = move_pinned(control, p, x0, dt)
        x_out[p] = x1
        v_out[p] = v1
        return
    v1 = v0 + particles.gravity * dt  # no spring force here
    if particles.drag_enabled != 0:
        # Air drag c (wind - v) taken at the new velocity (backward Euler): v1 = (v0 + dt (g + c/m wind)) /
        # (1 + dt c/m). Unconditionally stable; explicit drag diverges once dt c/m > 2 (light particles,
        # long steps), and the two agree to first order in dt.
        rate = particles.drag[p] * w
        v1 = (v1 + (rate * dt) * control.wind[0]) / (1.0 + rate * dt)
    x_out[p] = x0 + v1 * dt
    v_out[p] = v1


@wp.func
def solve_spring(
    springs: wp.array(dtype=wp.vec2i),
    rest: wp.array(dtype=float),
    stiffness: wp.array(dtype=float),
    damping: wp.array(dtype=float),
    inv_mass: wp.array(dtype=float),
    dt: float,
    s: int,
    x_prev: wp.array(dtype=wp.vec3),
    lambdas: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
):
    """One XPBD update of spring s: compliance 1/(k dt^2), damping gamma = kd / (k dt)."""
    ij = springs[s]
    i = ij[0]
    j = ij[1]
    wi = inv_mass[i]
    wj = inv_mass[j]
    k = stiffness[s]
    if wi + wj == 0.0 or k <= 0.0:
        return
    d = x[i] - x[j]
    length = wp.length(d)
    if length < 1.0e-9:
        return
    n = d / length
    alpha = 1.0 / (k * dt * dt)
    gamma = damping[s] / (k * dt)
    moved = wp.dot(n, (x[i] - x_prev[i]) - (x[j] - x_prev[j]))
    dlambda = (-(length - rest[s]) - alpha * lambdas[s] - gamma * moved) / ((1.0 + gamma) * (wi + wj) + alpha)
    lambdas[s] = lambdas[s] + dlambda
    x[i] = x[i] + (wi * dlambda) * n
    x[j] = x[j] - (wj * dlambda) * n


@wp.kernel
def xpbd_solve_color(
    # Model: the springs, ordered by colour
    springs: wp.array(dtype=wp.vec2i),
    rest: wp.array(dtype=float),
    stiffness: wp.array(dtype=float),
    damping: wp.array(dtype=float),
    # State in: the step's start
    x_prev: wp.array(dtype=wp.vec3),
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    dt: float,
    color_start: int,
    # Scratch: the springs' Lagrange multipliers, zeroed at the step's start
    lambdas: wp.array(dtype=float),
    # State out: positions, solved in place
    x: wp.array(dtype=wp.vec3),
):
    """One colour of springs in parallel (launch with the colour's spring count)."""
    solve_spring(springs, rest, stiffness, damping, inv_mass, dt, color_start + wp.tid(), x_prev, lambdas, x)


@wp.kernel
def xpbd_solve_serial(
    # Model: the springs, ordered by colour
    springs: wp.array(dtype=wp.vec2i),
    rest: wp.array(dtype=float),
    stiffness: wp.array(dtype=float),
    damping: wp.array(dtype=float),
    # State in: the step's start
    x_prev: wp.array(dtype=wp.vec3),
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    dt: float,
    spring_count: int,
    iterations: int,
    # Scratch: the springs' Lagrange multipliers
    lambdas: wp.array(dtype=float),
    # State out: positions, solved in place
    x: wp.array(dtype=wp.vec3),
):
    """Every iteration over every spring, in colour order, in one thread (launch dim 1): the CPU path."""
    for s in range(spring_count):
        lambdas[s] = 0.0
    for _iteration in range(iterations):
        for s in range(spring_count):
            solve_spring(springs, rest, stiffness, damping, inv_mass, dt, s, x_prev, lambdas, x)


@wp.kernel
def xpbd_finish(
    # Model:
    particles: ParticleModel,
    # State in: the step's start
    x_prev: wp.array(dtype=wp.vec3),
    # Control:
    control: ControlInputs,
    # In:
    dt: float,
    # State out: the solved positions, and velocities from them
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """Velocity from the step's displacement for free particles, then ground contact."""
    p = wp.tid()
    if control.inv_mass[p] == 0.0:
        return
    x1 = x[p]
    v1 = (x1 - x_prev[p]) / dt
    x1, v1 = apply_ground(particles, x1, v1)
    x[p] = x1
    v[p] = v1


def predict_xpbd(particles: ParticleModel, x_in: wp.array, v_in: wp.array, control: ControlInputs, dt: float,
                 x_out: wp.array, v_out: wp.array, *, record: bool = False):
    """Positions and velocities moved by the external forces alone (``xpbd_predict``)."""
    return launch(xpbd_predict, x_in.shape[0], [particles, x_in, v_in, control, dt], [x_out, v_out], x_in.device,
                  record)


def solve_xpbd_color(springs: list, x_prev: wp.array, inv_mass: wp.array, dt: float, begin: int, end: int,
                     lambdas: wp.array, x: wp.array, *, record: bool = False):
    """One XPBD update of the springs ``begin:end`` (one colour) in parallel; ``springs`` is
    [pairs, rest, stiffness, damping] ordered by colour."""
    return launch(xpbd_solve_color, end - begin, [*springs, x_prev, inv_mass, dt, begin, lambdas], [x], x.device,
                  record)


def solve_xpbd_in_order(springs: list, x_prev: wp.array, inv_mass: wp.array, dt: float, iterations: int,
                        lambdas: wp.array, x: wp.array, *, record: bool = False):
    """Every sweep over every spring, in colour order, in one thread (``xpbd_solve_serial``)."""
    count = lambdas.shape[0]
    return launch(xpbd_solve_serial, min(count, 1), [*springs, x_prev, inv_mass, dt, count, iterations, lambdas],
                  [x], x.device, record)


def finish_xpbd(particles: ParticleModel, x_prev: wp.array, control: ControlInputs, dt: float, x: wp.array,
                v: wp.array, *, record: bool = False):
    """Velocities from the step's displacement, then ground contact (``xpbd_finish``)."""
    return launch(xpbd_finish, x.shape[0], [particles, x_prev, control, dt], [x, v], x.device, record)
