"""Integrators: convergence order, stability at the extremes, long runs, degenerate geometry."""

import math

import numpy as np
import pytest
from conftest import single_spring_scene, spring_material

import warp_cloth as wc
from warp_cloth.experiments import seed_hanging_scene

ALL = ["symplectic_euler", "explicit_euler", "rk4", "implicit_euler"]


def _spring_error(integrator, dt, t_end=0.5, amplitude=0.05, *, device="cpu"):
    """Phase-space distance to the exact oscillation at t_end (position and velocity / omega, so no cancelling)."""
    mass, k, rest = 0.1, 10.0, 0.5
    omega = math.sqrt(k / mass)
    scene, x0 = single_spring_scene(mass=mass, k=k, rest=rest, stretch=amplitude)
    sim = wc.Simulator(scene, integrator=integrator, dt=dt, strain_limit=None, device=device, force=True)
    sim.set_positions(x0)
    steps = round(t_end / dt)
    sim.step(steps)
    t_end = steps * dt  # the time actually reached
    x_error = float(sim.positions()[1, 0]) - (rest + amplitude * math.cos(omega * t_end))
    v_error = float(sim.velocities()[1, 0]) + amplitude * omega * math.sin(omega * t_end)
    return math.hypot(x_error, v_error / omega)


@pytest.mark.parametrize(("integrator", "order", "steps"), [
    ("symplectic_euler", 1.0, [4e-3, 2e-3, 1e-3]),
    ("explicit_euler", 1.0, [4e-3, 2e-3, 1e-3]),
    ("implicit_euler", 1.0, [4e-3, 2e-3, 1e-3]),
    # omega dt from 0.3 to 0.1: below that, rk4's error reaches float32 rounding
    ("rk4", 4.0, [3e-2, 2e-2, 1.5e-2, 1e-2]),
])
def test_observed_order_of_convergence(device, integrator, order, steps):
    amplitude = 0.2 if integrator == "rk4" else 0.05
    errors = [_spring_error(integrator, dt, t_end=2.0 if integrator == "rk4" else 0.5, amplitude=amplitude,
                          device=device) for dt in steps]
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert slope == pytest.approx(order, abs=0.3), f"errors {errors}"


def test_stable_dt_names_the_limit_and_forward_euler_needs_damping():
    undamped = wc.Scene(wc.Cloth.grid(nx=4, ny=4, spacing=0.05, particle_mass=0.01, material=spring_material(k=100.0)))
    symplectic = wc.stable_dt(undamped, "symplectic_euler")
    rk4 = wc.stable_dt(undamped, "rk4")
    forward = wc.stable_dt(undamped, "explicit_euler")
    assert 0 < symplectic.dt < rk4.dt and rk4.dt == pytest.approx(symplectic.dt * math.sqrt(2.0))
    assert forward.dt == 0.0 and "unstable at any step" in forward.note
    assert wc.stable_dt(undamped, "implicit_euler").dt == math.inf
    assert set(symplectic.spring_types) == {"structural", "shear", "bending"}
    assert sum(symplectic.spring_types.values()) == pytest.approx(1.0)
    damped = wc.Scene(wc.Cloth.grid(nx=4, ny=4, spacing=0.05, particle_mass=0.01,
                                    material=spring_material(k=100.0, d=0.1)))
    assert wc.stable_dt(damped, "explicit_euler").dt > 0.0
    with pytest.raises(ValueError, match="no stable step"):
        wc.Simulator(undamped, integrator="explicit_euler", dt="auto", device="cpu")


@pytest.mark.parametrize("integrator", ["symplectic_euler", "rk4"])
def test_inside_0_9_of_the_stable_step_an_undamped_lattice_never_diverges(device, integrator):
    cloth = wc.Cloth.grid(nx=6, ny=6, spacing=0.05, particle_mass=0.01, material=spring_material(k=1000.0))
    scene = wc.Scene(cloth, gravity=(0, 0, 0))
    sim = wc.Simulator(scene, integrator=integrator, dt="auto", dt_safety=0.9, strain_limit=None, device=device)
    rng = np.random.default_rng(1)
    sim.set_positions(cloth.positions + rng.normal(0, 0.005, cloth.positions.shape).astype(np.float32))
    sim.run(duration=3000 * sim.dt, fps=1.0 / (100 * sim.dt))
    assert sim.metrics()["max_speed"] < 10.0


@pytest.mark.parametrize("integrator", ALL)
def test_stability_sweep_never_returns_nan(device, integrator):
    outcomes = {"finite": 0, "diverged": 0}
    for k in (1e-3, 1.0, 1e3, 1e6):
        for mass in (1e-5, 1e-2, 10.0):
            for dt in (1e-6, 1e-4, 1e-2, 1e-1):
                cloth = wc.Cloth.grid(nx=3, ny=3, spacing=0.05, particle_mass=mass, material=spring_material(k=k))
                scene = wc.Scene(cloth).pin([0])
                sim = wc.Simulator(scene, integrator=integrator, dt=dt, strain_limit=None, device=device, force=True,
                                   cg_max_iterations=20)
                sim.set_velocities(np.full((9, 3), 0.1))
                frame = 10 * dt
                try:
                    sim.run(duration=20 * frame, fps=1.0 / frame)
                except wc.SimulationDiverged as error:
                    # caught within one frame of going bad: the step count is at most one frame past
                    assert error.step <= sim.steps
                    outcomes["diverged"] += 1
                    continue
                assert np.all(np.isfinite(sim.positions())) and np.all(np.isfinite(sim.velocities()))
                outcomes["finite"] += 1
    assert outcomes["finite"] > 0
    if integrator == "implicit_euler":
        assert outcomes["diverged"] == 0
    else:
        assert outcomes["diverged"] > 0  # the sweep reaches steps no explicit scheme survives


def test_implicit_euler_is_bounded_at_a_30fps_step_for_stiffness_up_to_1e6(device):
    for k in (1e2, 1e4, 1e6):
        cloth = wc.Cloth.grid(nx=5, ny=5, spacing=0.05, particle_mass=1e-3, material=spring_material(k=k, d=0.01))
        scene = wc.Scene(cloth).pin([0, 4])
        sim = wc.Simulator(scene, integrator="implicit_euler", dt=1.0 / 30.0, strain_limit=None, device=device)
        sim.run(duration=2.0, fps=30)
        x = sim.positions()
        assert np.all(np.isfinite(x))
        assert np.abs(x - cloth.positions).max() < 2.0, f"k = {k}"


def test_a_long_damped_run_ends_at_rest_with_pins_in_place(device):
    scene = seed_hanging_scene()
    sim = wc.Simulator(scene, dt=1e-3, strain_limit=0.1, device=device)
    sim.run(duration=100.0, fps=1.0)  # 1e5 steps
    assert sim.steps == 100_000
    x, v = sim.positions(), sim.velocities()
    kinetic = 0.5 * float((scene.cloth.masses[:, None] * v * v).sum())
    assert kinetic < 1e-6
    assert np.array_equal(x[scene.pinned], scene.cloth.positions[scene.pinned])


@pytest.mark.parametrize("integrator", ALL)
def test_degenerate_geometry_stays_finite(device, integrator):
    material = spring_material(k=10.0, d=0.01)
    # a zero-length spring and coincident particles joined by a spring with rest length > 0
    cloth = wc.Cloth([[0, 0, 0], [0, 0, 0], [0.1, 0, 0], [0.1, 0, 0]], masses=[1, 1, 1, 1], material=material,
                     springs={"structural": [[0, 1], [2, 3], [1, 2]]})
    cloth._rest_positions = np.array([[0, 0, 0], [0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], dtype=np.float64)
    sim = wc.Simulator(wc.Scene(cloth), integrator=integrator, dt=1e-3, device=device)
    sim.run(duration=0.1, fps=30)
    assert np.all(np.isfinite(sim.positions())) and np.all(np.isfinite(sim.velocities()))
    # a fully pinned cloth and a single free particle
    pinned = wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1)).pin(range(9))
    still = wc.Simulator(pinned, integrator=integrator, dt=1e-3, device=device)
    still.run(duration=0.1, fps=30)
    assert np.array_equal(still.positions(), pinned.cloth.positions)
    lone = wc.Scene(wc.Cloth([[0, 0, 1], [0, 0, 0]], springs={}, masses=[1, 1], material=material)).pin([1])
    falling = wc.Simulator(lone, integrator=integrator, dt=1e-3, device=device)
    falling.run(duration=0.1, fps=30)
    assert falling.positions()[0, 2] == pytest.approx(1.0 - 0.5 * 9.81 * 0.01, abs=2e-3)
