"""value_and_grad's gradients against central finite differences of an independent float64 run.

The oracle is tests/reference64.py's DoublePrecisionReference (a numpy twin of the step), fed
with the test's own float64 physics (rest lengths from the rest shape, per-spring coefficients,
inverse masses from density, drag from air damping), and a float64 loss computed here. Every
``wrt`` field is checked on a hanging cloth with strain limiting (active, checked), on the same
cloth without it, and on a cloth thrown onto the ground with friction (sliding, checked).
Vector fields are checked along a random direction.
"""

import math

import numpy as np
import pytest
from reference64 import DoublePrecisionReference

import warp_cloth as wc
from warp_cloth.materials import SPRING_TYPES

COEFFICIENT = {"structural": "structural", "shear": "shear", "bending": "bending", "stitch": "structural"}
DT = 1e-3


def hanging_scene():
    material = wc.Material(density=0.2, k_structural=0.4, k_shear=0.05, k_bending=0.01, d_structural=0.01,
                           d_shear=0.002, d_bending=0.0005, air_damping=0.3, thickness=0.002)
    cloth = wc.Cloth.grid(nx=4, ny=3, spacing=0.05, material=material, origin=(0.0, 0.0, 0.3), plane="xz")
    scene = wc.Scene(cloth, ground=True, wind=(1.0, 0.5, 0.2))
    scene.pin([0, 3])
    return scene


def thrown_scene():
    material = wc.Material(density=0.2, k_structural=5.0, k_shear=0.5, k_bending=0.05, d_structural=0.02,
                           d_shear=0.002, d_bending=0.0002, air_damping=0.3, thickness=0.002)
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=0.05, material=material, origin=(0.0, 0.0, 0.004), plane="xy")
    return wc.Scene(cloth, ground=True, ground_friction=0.5, wind=(0.3, 0.0, 0.0))


def start_values(scene, velocities) -> dict:
    material = scene.cloth.material
    values = {name: getattr(material, name) for name in wc.diff.MATERIAL_FIELDS}
    values.update(ground_friction=scene.ground_friction, wind=np.asarray(scene.wind, dtype=np.float64),
                  initial_positions=scene.cloth.positions.astype(np.float64), initial_velocities=velocities)
    return values


def reference_run(scene, values, *, steps, strain_limit, iterations=8, at_steps=()):
    """Positions (float64) at each of ``at_steps``, from the test's own physics for ``values``."""
    cloth = scene.cloth
    model = wc.Model.from_scene(scene, "cpu")
    kinds = np.repeat(np.arange(len(SPRING_TYPES)), model.spring_type_counts)
    stiffness = np.array([values[f"k_{COEFFICIENT[t]}"] for t in SPRING_TYPES])[kinds]
    damping = np.array([values[f"d_{COEFFICIENT[t]}"] for t in SPRING_TYPES])[kinds]
    pinned = np.zeros(cloth.particle_count, dtype=bool)
    pinned[scene.pinned] = True
    masses = cloth.masses.astype(np.float64) * values["density"] / cloth.material.density
    inv_mass = np.where(pinned, 0.0, 1.0 / masses)
    physics = {"rest_positions": cloth.rest_positions, "stiffness": stiffness, "damping": damping,
               "inv_mass": inv_mass, "drag": values["air_damping"] * cloth.areas.astype(np.float64)}
    ref = DoublePrecisionReference(model, values["initial_positions"], dt=DT, strain_limit=strain_limit,
                                   iterations=iterations, wind=values["wind"], physics=physics)
    ref.friction = values["ground_friction"]
    ref.floor = scene.ground_height + 0.5 * values["thickness"]
    ref.v = np.where(pinned[:, None], 0.0, values["initial_velocities"])
    out = {}
    for step in range(1, steps + 1):
        ref.step()
        if step in at_steps:
            out[step] = ref.x.copy()
    return out


def position_loss(positions: dict, targets: dict) -> float:
    return float(np.mean([np.mean(np.sum((positions[s] - targets[s]) ** 2, axis=1)) for s in targets]))


def finite_difference(scene, values, name, direction, loss_of, *, relative=1e-6, **run):
    """Central difference of the float64 loss along ``direction`` of parameter ``name``."""
    base = values[name]
    h = relative * max(float(np.max(np.abs(base))), 1e-3)
    losses = []
    for sign in (1.0, -1.0):
        changed = dict(values)
        changed[name] = base + sign * h * direction
        losses.append(loss_of(reference_run(scene, changed, **run)))
    return (losses[0] - losses[1]) / (2.0 * h)


def check_every_field(scene, names, *, strain_limit, velocities, steps=60, seed=0):
    rng = np.random.default_rng(seed)
    n = scene.cloth.particle_count
    at = (steps // 2, steps)
    targets = {s: scene.cloth.positions + rng.normal(0.0, 0.02, (n, 3)) for s in at}
    loss = wc.diff.PositionLoss(np.stack([targets[s] for s in at]), times=[s * DT for s in at])
    value, grads = wc.diff.value_and_grad(scene, loss, names, duration=steps * DT, dt=DT, strain_limit=strain_limit,
                                          device="cpu", initial_velocities=velocities)
    values = start_values(scene, velocities)
    run = {"steps": steps, "strain_limit": strain_limit, "at_steps": at}
    assert value == pytest.approx(position_loss(reference_run(scene, values, **run), targets), rel=1e-4)
    errors = {}
    for name in names:
        if np.ndim(values[name]) == 0:
            direction, ad = 1.0, grads[name]
        else:
            direction = rng.normal(size=np.shape(values[name]))
            ad = float(np.sum(grads[name] * direction))
        fd = finite_difference(scene, values, name, direction, lambda p: position_loss(p, targets), **run)
        errors[name] = (ad, fd)
        assert abs(ad - fd) <= 1e-3 * abs(fd), f"{name}: reverse mode {ad:.6g}, finite differences {fd:.6g}"
    return grads, errors


def moving_velocities(scene, speed, seed=1):
    return np.random.default_rng(seed).normal(0.0, speed, (scene.cloth.particle_count, 3))


def test_every_material_field_wind_and_initial_state_with_active_strain_limiting():
    scene = hanging_scene()
    velocities = moving_velocities(scene, 0.2)
    values = start_values(scene, velocities)
    run = {"steps": 60, "at_steps": (60,)}
    limited = reference_run(scene, values, strain_limit=0.1, **run)[60]
    free = reference_run(scene, values, strain_limit=None, **run)[60]
    assert np.max(np.abs(limited - free)) > 1e-3  # the limiter changes this run: its derivative is exercised
    names = ["k_structural", "k_shear", "k_bending", "d_structural", "d_shear", "d_bending", "density", "air_damping",
             "wind", "initial_positions", "initial_velocities"]
    grads, _ = check_every_field(scene, names, strain_limit=0.1, velocities=velocities)
    # Pinned particles start at rest whatever is given: their initial velocity has no effect.
    assert np.all(grads["initial_velocities"][scene.pinned] == 0.0)
    assert np.any(grads["initial_velocities"][1] != 0.0)


def test_gradients_without_strain_limiting():
    scene = hanging_scene()
    check_every_field(scene, ["k_structural", "d_shear", "density", "air_damping", "wind", "initial_positions"],
                      strain_limit=None, velocities=moving_velocities(scene, 0.2), steps=40)


def test_ground_friction_thickness_and_state_through_sliding_contact():
    scene = thrown_scene()
    velocities = np.tile([1.0, 0.4, -0.3], (scene.cloth.particle_count, 1)) + moving_velocities(scene, 0.05)
    values = start_values(scene, velocities)
    end = reference_run(scene, values, steps=30, strain_limit=0.1, at_steps=(30,))[30]
    floor = 0.5 * scene.cloth.material.thickness
    assert np.all(np.abs(end[:, 2] - floor) < 1e-9)  # every particle is on the ground at the end
    names = ["ground_friction", "thickness", "k_structural", "density", "air_damping", "initial_velocities",
             "initial_positions"]
    grads, _ = check_every_field(scene, names, strain_limit=0.1, velocities=velocities, steps=30)
    assert grads["ground_friction"] != 0.0 and grads["thickness"] != 0.0  # sliding, not sticking


def test_chamfer_and_keypoint_losses_against_float64_formulas():
    scene = hanging_scene()
    velocities = moving_velocities(scene, 0.2)
    rng = np.random.default_rng(3)
    points = scene.cloth.positions[::2] + rng.normal(0.0, 0.02, (6, 3))
    keypoints = rng.normal(0.0, 0.05, (2, 3)) + scene.cloth.positions[[8, 11]]
    steps = 40

    def chamfer(x):
        d = np.sum((x[:, None, :] - points[None, :, :]) ** 2, axis=2)
        return float(np.mean(d.min(axis=1)) + np.mean(d.min(axis=0)))

    def keypoint(x):
        return float(np.mean(np.sum((x[[8, 11]] - keypoints) ** 2, axis=1)))

    loss = wc.diff.ChamferLoss(points) + 0.5 * wc.diff.KeypointLoss(["bottom_left", 11], keypoints)
    value, grads = wc.diff.value_and_grad(scene, loss, ["k_structural", "initial_positions"], duration=steps * DT,
                                          dt=DT, device="cpu", initial_velocities=velocities)
    values = start_values(scene, velocities)
    run = {"steps": steps, "strain_limit": 0.1, "at_steps": (steps,)}

    def loss_of(positions):
        return chamfer(positions[steps]) + 0.5 * keypoint(positions[steps])

    assert scene.cloth.points["bottom_left"] == 8
    assert value == pytest.approx(loss_of(reference_run(scene, values, **run)), rel=1e-4)
    fd = finite_difference(scene, values, "k_structural", 1.0, loss_of, **run)
    assert grads["k_structural"] == pytest.approx(fd, rel=1e-2)
    direction = rng.normal(size=(scene.cloth.particle_count, 3))
    fd = finite_difference(scene, values, "initial_positions", direction, loss_of, **run)
    assert float(np.sum(grads["initial_positions"] * direction)) == pytest.approx(fd, rel=1e-2)


def test_a_single_springs_period_derivative_matches_the_analytic_one():
    """x(t) = (v0 / w) sin(w t), w = sqrt(k / m): dP/dk = -pi sqrt(m) k^-1.5 recovered from d x(T) / dk."""
    mass, k, v0, T, dt = 0.1, 10.0, 0.1, 0.3, 5e-4
    cloth = wc.Cloth([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]], springs={"structural": [[0, 1]]}, masses=[mass, mass],
                     material=wc.Material(density=1.0, k_structural=k, k_shear=k, k_bending=k, d_structural=0.0,
                                          d_shear=0.0, d_bending=0.0))
    scene = wc.Scene(cloth, gravity=(0.0, 0.0, 0.0))
    scene.pin([0])
    offset = 10.0  # a target 10 m behind: L = (x - c)^2 with x - c > 0, so dx/dk = dL/dk / (2 sqrt(L))
    loss = wc.diff.PositionLoss([[0.5 - offset, 0.0, 0.0]], particles=[1])
    value, grads = wc.diff.value_and_grad(scene, loss, "k_structural", duration=T, dt=dt, strain_limit=None,
                                          device="cpu", initial_velocities=[[0, 0, 0], [v0, 0, 0]])
    dx_dk = grads["k_structural"] / (2.0 * math.sqrt(value))
    w = math.sqrt(k / mass)
    dw_dk = 1.0 / (2.0 * math.sqrt(k * mass))
    analytic_dx_dk = v0 * dw_dk * (T * math.cos(w * T) / w - math.sin(w * T) / w ** 2)
    assert dx_dk == pytest.approx(analytic_dx_dk, rel=1e-2)
    dw_dk_simulated = dx_dk / (v0 * (T * math.cos(w * T) / w - math.sin(w * T) / w ** 2))
    period_derivative = -2.0 * math.pi / w ** 2 * dw_dk_simulated
    assert period_derivative == pytest.approx(-math.pi * math.sqrt(mass) * k ** -1.5, rel=1e-2)
