"""Physics against known answers: spring period, free fall, pins, energy, drag, friction."""

import math

import numpy as np
import pytest
from conftest import single_spring_scene, spring_material
from reference64 import DoublePrecisionReference

import warp_cloth as wc


def _displacement_history(sim, steps, every):
    values = []
    for _ in range(steps // every):
        sim.step(every)
        values.append(sim.positions()[1, 0])
    return np.array(values)


@pytest.mark.parametrize("integrator", ["symplectic_euler", "explicit_euler"])
def test_single_spring_period(device, integrator):
    mass, k, rest, dt = 0.1, 10.0, 0.5, 1.0e-4
    scene, x0 = single_spring_scene(mass=mass, k=k, rest=rest)
    # undamped forward Euler is unstable at any step (slowly, here): force it past the refusal
    sim = wc.Simulator(scene, integrator=integrator, dt=dt, strain_limit=None, device=device, force=True)
    sim.set_positions(x0)
    expected = 2.0 * math.pi * math.sqrt(mass / k)
    every = 5
    history = _displacement_history(sim, int(3.2 * expected / dt), every) - rest
    times = (np.arange(len(history)) + 1) * every * dt
    rising = np.flatnonzero((history[:-1] < 0.0) & (history[1:] >= 0.0))
    crossings = times[rising] - history[rising] * (times[rising + 1] - times[rising]) / (
        history[rising + 1] - history[rising])
    assert len(crossings) >= 2
    period = np.diff(crossings).mean()
    assert period == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize("integrator", ["symplectic_euler", "explicit_euler"])
def test_free_fall(device, integrator):
    g, dt, steps = 9.81, 1.0e-3, 500
    cloth = wc.Cloth([[0.0, 0.0, 10.0], [1.0, 0.0, 10.0]], springs={}, masses=[1.0, 1.0],
                     material=spring_material())  # no air drag
    sim = wc.Simulator(wc.Scene(cloth, gravity=(0.0, 0.0, -g)), integrator=integrator, dt=dt,
                       strain_limit=None, device=device)
    sim.step(steps)
    t = steps * dt
    drop = 10.0 - sim.positions()[:, 2]
    # Euler's known bias is g dt t / 2 (ahead for symplectic, behind for forward Euler).
    np.testing.assert_allclose(drop, 0.5 * g * t * t, atol=0.5 * g * dt * t + 1e-5)
    np.testing.assert_allclose(sim.velocities()[:, 2], -g * t, rtol=1e-4)


def test_pinned_particles_are_bit_identical_after_1000_steps(device, seed_hanging_scene):
    scene = seed_hanging_scene
    scene.pin([9])
    before = scene.cloth.positions[scene.pinned].copy()
    sim = wc.Simulator(scene, dt=1.0e-3, strain_limit=0.1, device=device)
    sim.step(1000)
    after = sim.positions()[scene.pinned]
    assert np.array_equal(before, after)
    assert np.all(sim.velocities()[scene.pinned] == 0.0)
    assert not np.allclose(sim.positions(), scene.cloth.positions)  # the rest did move


def _spring_energy(sim, mass, k, rest):
    x, v = sim.positions().astype(np.float64), sim.velocities().astype(np.float64)
    stretch = np.linalg.norm(x[1] - x[0]) - rest
    return 0.5 * mass * np.dot(v[1], v[1]) + 0.5 * k * stretch * stretch


@pytest.mark.parametrize(("integrator", "bounded"), [("symplectic_euler", True), ("explicit_euler", False)])
def test_energy_of_undamped_spring(device, integrator, bounded):
    mass, k, rest = 0.1, 10.0, 0.5
    omega = math.sqrt(k / mass)
    dt = 0.01 / omega  # omega dt = 0.01
    scene, x0 = single_spring_scene(mass=mass, k=k, rest=rest)
    sim = wc.Simulator(scene, integrator=integrator, dt=dt, strain_limit=None, device=device, force=True)
    sim.set_positions(x0)
    e0 = _spring_energy(sim, mass, k, rest)
    ratios = []
    for _ in range(100):
        sim.step(100)
        ratios.append(_spring_energy(sim, mass, k, rest) / e0)
    ratios = np.array(ratios)
    if bounded:
        assert np.abs(ratios - 1.0).max() < 0.02
    else:
        # forward Euler multiplies the energy by (1 + (omega dt)^2) each step: e^1 over 10^4 steps
        assert ratios[-1] == pytest.approx((1.0 + 1e-4) ** 10_000, rel=0.05)
        assert np.all(np.diff(ratios) > 0.0)


def test_air_drag_relaxes_to_wind_speed(device):
    mass, drag_per_area, area = 0.01, 0.5, 0.02
    wind = np.array([2.0, 0.0, 0.0])
    cloth = wc.Cloth([[0, 0, 0], [1, 0, 0]], springs={}, masses=[mass, mass],
                     areas=[area, area], material=spring_material(air_damping=drag_per_area))
    sim = wc.Simulator(wc.Scene(cloth, gravity=(0, 0, 0), wind=wind), dt=1.0e-4, strain_limit=None,
                       device=device)
    t = 0.5
    sim.step(round(t / 1.0e-4))
    rate = drag_per_area * area / mass
    expected = wind[0] * (1.0 - math.exp(-rate * t))
    np.testing.assert_allclose(sim.velocities()[:, 0], expected, rtol=2e-3)


def test_ground_friction_stops_a_sliding_particle_at_the_coulomb_distance(device):
    mu, g, v0, dt = 0.4, 9.81, 1.0, 1.0e-4
    material = spring_material()
    cloth = wc.Cloth([[0, 0, 0.001], [0, 1, 0.001]], springs={}, masses=[1.0, 1.0], material=material)
    sim = wc.Simulator(wc.Scene(cloth, ground=True, ground_friction=mu), dt=dt, strain_limit=None,
                       device=device)
    sim.set_velocities([[v0, 0, 0], [v0, 0, 0]])
    sim.step(round(0.5 / dt))
    distance = sim.positions()[:, 0]
    np.testing.assert_allclose(distance, v0 * v0 / (2 * mu * g), rtol=0.01)
    np.testing.assert_allclose(sim.velocities(), 0.0, atol=1e-6)
    np.testing.assert_allclose(sim.positions()[:, 2], 0.5 * material.thickness, atol=1e-7)


def test_a_driven_pin_moves_at_its_velocity_and_drags_the_cloth(device):
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=0.05, material=wc.materials.SEED_TABLE_I)
    scene = wc.Scene(cloth, ground=True, ground_height=-0.001).pin([0, 3])
    sim = wc.Simulator(scene, dt=1e-3, strain_limit=0.1, device=device)
    sim.set_pin_velocity([0], (0.0, 0.0, 0.5))  # a gripper lifts corner 0 at 0.5 m/s
    sim.step(400)
    x = sim.positions()
    np.testing.assert_allclose(x[0], cloth.positions[0] + [0.0, 0.0, 0.2], atol=1e-5)
    np.testing.assert_allclose(sim.velocities()[0], [0.0, 0.0, 0.5], atol=1e-6)
    assert np.array_equal(x[3], cloth.positions[3])  # the other pin holds
    assert x[1, 2] > 0.05  # its neighbour was pulled up
    with pytest.raises(ValueError, match="not pinned"):
        sim.set_pin_velocity([5], (0, 0, 1))


def test_wind_can_change_during_a_run(device):
    cloth = wc.Cloth([[0, 0, 0], [1, 0, 0]], springs={}, masses=[0.01, 0.01], areas=[0.02, 0.02],
                     material=spring_material(air_damping=0.5))
    sim = wc.Simulator(wc.Scene(cloth, gravity=(0, 0, 0)), dt=1e-3, strain_limit=None, device=device)
    sim.step(100)
    assert np.allclose(sim.velocities(), 0.0)  # still air
    sim.control.set_wind((0.0, 3.0, 0.0))
    sim.step(2000)
    np.testing.assert_allclose(sim.velocities()[:, 1], 3.0 * (1 - math.exp(-1.0 * 2.0)), rtol=2e-3)
    with pytest.raises(ValueError, match="wind"):
        sim.control.set_wind((0.0, math.nan, 0.0))


@pytest.mark.parametrize("serial", [True, False])
def test_a_lattice_with_unequal_spacings_uses_each_springs_own_rest_length(device, serial):
    a, b, nx, ny = 0.04, 0.07, 6, 5  # 6 x 5: interior particles (the branch-free paths) and edges
    material = wc.Material(density=0.2, k_structural=20.0, k_shear=5.0, k_bending=2.0, d_structural=0.01,
                           d_shear=0.005, d_bending=0.002, air_damping=0.3, thickness=0.002)
    cloth = wc.Cloth.grid(nx=nx, ny=ny, spacing=(a, b), material=material, origin=(0, 0, 1.0), plane="xz")
    # the geometry: springs along i come first in each type, then those along j
    along_i, along_j, bend_i, bend_j = (nx - 1) * ny, nx * (ny - 1), (nx - 2) * ny, nx * (ny - 2)
    np.testing.assert_allclose(cloth.rest_lengths("structural"), [a] * along_i + [b] * along_j, rtol=1e-6)
    np.testing.assert_allclose(cloth.rest_lengths("shear"), np.hypot(a, b), rtol=1e-6)
    np.testing.assert_allclose(cloth.rest_lengths("bending"), [2 * a] * bend_i + [2 * b] * bend_j, rtol=1e-6)
    # the lattice kernels compute rest lengths from the spacings: run them against a float64 twin
    # whose rest lengths are the distances in the lattice as laid out here
    jj, ii = np.mgrid[0:ny, 0:nx]
    laid_out = np.stack([ii.reshape(-1) * a, np.zeros(nx * ny), 1.0 - jj.reshape(-1) * b], axis=1)
    sim = wc.Simulator(wc.Scene(cloth).pin([0, nx - 1]), dt=1e-3, strain_limit=None, spring_kernel="lattice",
                       serial=serial, device=device)
    assert sim.solver.use_lattice
    reference = DoublePrecisionReference(sim.model, laid_out, dt=1e-3, strain_limit=None, iterations=1,
                                         physics={"rest_positions": laid_out})
    # start sheared and squeezed, so every spring type is far from rest and the bending springs push
    start = laid_out + np.outer(jj.reshape(-1), [0.3 * a, 0.0, 0.2 * b]) * (ii.reshape(-1, 1) > 0)
    start[[0, nx - 1]] = laid_out[[0, nx - 1]]
    sim.set_positions(start.astype(np.float32))
    reference.x = start.astype(np.float32).astype(np.float64)
    for _ in range(200):
        reference.step()
    sim.step(200)
    moved = np.abs(reference.x - start).max()
    assert moved > 0.02
    # float32 rounding: 0.14 um (measured, CPU); a bending spring at 2 b instead of 2 a: 27 mm or more
    np.testing.assert_allclose(sim.positions(), reference.x, atol=1e-5)
