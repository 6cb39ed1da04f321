"""XPBD: exact static springs, convergence to the force-based rest shape with iterations, stability, pins."""

import itertools

import numpy as np
import pytest

import warp_cloth as wc

CLOTH_MATERIAL = wc.Material(density=0.2, k_structural=30.0, k_shear=3.0, k_bending=0.3, d_structural=0.2,
                             d_shear=0.02, d_bending=0.002, air_damping=0.5, thickness=0.002)


def hung_cloth(material=CLOTH_MATERIAL):
    cloth = wc.Cloth.grid(nx=8, ny=8, spacing=0.05, material=material, origin=(0, 0, 1.0), plane="xz")
    return wc.Scene(cloth).pin([0, 7])


def test_a_hanging_spring_stretches_by_m_g_over_k(device):
    material = wc.Material(density=1.0, k_structural=10.0, k_shear=10.0, k_bending=10.0, d_structural=0.5,
                           d_shear=0.0, d_bending=0.0, air_damping=0.0, thickness=0.002)
    cloth = wc.Cloth([[0, 0, 0], [0, 0, -0.5]], springs={"structural": [[0, 1]]}, masses=[0.1, 0.1],
                     material=material)
    sim = wc.Simulator(wc.Scene(cloth).pin([0]), integrator="xpbd", dt=1e-2, strain_limit=None, device=device)
    sim.run(10.0)
    assert -sim.positions()[1, 2] - 0.5 == pytest.approx(0.1 * 9.81 / 10.0, rel=1e-3)
    assert np.array_equal(sim.positions()[0], cloth.positions[0])


def test_more_iterations_converge_to_the_force_based_rest_shape(device):
    reference = wc.Simulator(hung_cloth(), dt=2e-4, strain_limit=None, device=device)
    reference.run(3.0)
    errors = []
    for iterations in (1, 4, 16, 64):
        sim = wc.Simulator(hung_cloth(), integrator="xpbd", dt=1 / 60, strain_limit=None, device=device,
                           xpbd_iterations=iterations)
        sim.run(3.0)
        errors.append(float(np.sqrt(((sim.positions() - reference.positions()) ** 2).sum(axis=1).mean())))
    assert errors == sorted(errors, reverse=True)  # one sweep leaves it too soft; more sweeps approach k
    assert errors[0] > 0.03 and errors[-1] < 2e-3


def test_xpbd_stays_bounded_at_a_frame_step_for_very_stiff_springs(device):
    stiff = wc.Material(density=0.2, k_structural=1e6, k_shear=1e5, k_bending=1e4, d_structural=10.0,
                        d_shear=1.0, d_bending=0.1, air_damping=0.3, thickness=0.002)
    sim = wc.Simulator(hung_cloth(stiff), integrator="xpbd", dt=1 / 30, strain_limit=None, device=device)
    assert sim.stable_dt() == float("inf")
    result = sim.run(2.0, fps=30)
    assert np.all(np.isfinite(sim.positions())) and result.metrics["max_speed"] < 1.0
    # Bounded, but 8 sweeps cannot make k = 1e6 rigid at 1/30 s: it stretches by 0.27 (measured);
    # forward-integrated springs that stiff would need dt below 1e-5 s.
    assert 0.1 < result.metrics["max_strain"] < 0.5


def test_the_colour_launches_equal_the_serial_sweep(device):
    runs = []
    for serial in (True, False):
        sim = wc.Simulator(hung_cloth(), integrator="xpbd", dt=1 / 120, device=device, serial=serial)
        sim.step(60)
        runs.append(sim.positions())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_xpbd_in_a_batch_matches_its_lone_run_to_the_bit(device):
    scenes = [hung_cloth(), hung_cloth()]
    batch = wc.Simulator(scenes, integrator="xpbd", dt=1 / 120, device=device)
    batch.set_velocities(np.tile([[0.0, 0.3, 0.0]], (2 * 64, 1)) * np.repeat([[0.0], [1.0]], 64, axis=0))
    batch.step(60)
    alone = wc.Simulator(hung_cloth(), integrator="xpbd", dt=1 / 120, device=device)
    alone.step(60)
    assert np.array_equal(batch.positions(0), alone.positions())
    assert not np.array_equal(batch.positions(1), alone.positions())


def _light_cloth(k=1e-3, mass=1e-5):
    """A 3 x 3 cloth of 10 mg particles on springs of 1 mN/m, hung by a corner: drag dominates every force."""
    material = wc.Material(density=0.2, k_structural=k, k_shear=k / 10, k_bending=k / 100, d_structural=0.0,
                           d_shear=0.0, d_bending=0.0, air_damping=0.3, thickness=0.002)
    cloth = wc.Cloth.grid(nx=3, ny=3, spacing=0.05, material=material, particle_mass=mass, origin=(0, 0, 1.0),
                          plane="xz")
    return wc.Scene(cloth).pin([0])


def test_drag_on_light_particles_at_a_long_step_stays_bounded(device):
    # dt c/m = 7.5 on the middle particle: explicit drag multiplied its velocity by -6.5 a step and
    # reached 5290 m/s within 1 s. Drag taken at the new velocity damps at any step.
    sim = wc.Simulator(_light_cloth(), integrator="xpbd", dt=0.1, strain_limit=None, device=device)
    sim.step(10)
    # no particle falls faster than its terminal speed m g / c (0.52 m/s for a corner's quarter cell)
    assert np.all(np.isfinite(sim.velocities())) and np.abs(sim.velocities()).max() < 0.6


@pytest.mark.parametrize("dt", [1e-2, 0.5])
def test_a_falling_particle_reaches_its_terminal_velocity(device, dt):
    mass, area, air_damping, g = 0.001, 0.02, 1.0, 9.81
    c = air_damping * area  # drag coefficient [kg/s]; dt c / m = 0.2 and 10 (explicit drag diverges past 2)
    rate = c / mass
    wind = np.array([0.3, 0.0, 0.0])
    material = wc.Material(density=1.0, k_structural=1.0, k_shear=1.0, k_bending=1.0, d_structural=0.0,
                           d_shear=0.0, d_bending=0.0, air_damping=air_damping, thickness=0.002)
    cloth = wc.Cloth([[0, 0, 1.0], [1, 0, 1.0]], springs={}, masses=[mass, mass], areas=[area, area], material=material)
    sim = wc.Simulator(wc.Scene(cloth, gravity=(0, 0, -g), wind=wind), integrator="xpbd", dt=dt,
                       strain_limit=None, device=device)
    terminal = wind + [0.0, 0.0, -mass * g / c]
    # from rest, n steps of drag at the new velocity: v_n = v_terminal (1 - (1 + dt c / m)^-n), which is
    # v_terminal (1 - exp(-c t / m)) to first order in dt (explicit drag: (1 - dt c / m)^n)
    sim.step(5)
    np.testing.assert_allclose(sim.velocities(), np.tile(terminal * (1 - (1 + dt * rate) ** -5.0), (2, 1)),
                               rtol=1e-3, atol=1e-6)
    sim.step(max(round(20.0 / rate / dt), 10))  # 20 time constants, or 10 more steps
    # float32 positions differenced over dt limit the velocity's precision (XPBD's v = dx / dt)
    np.testing.assert_allclose(sim.velocities(), np.tile(terminal, (2, 1)), rtol=1e-3, atol=1e-6)


@pytest.mark.parametrize("strain_limit", [None, 0.1])
def test_xpbd_stays_bounded_at_the_corners_of_the_extremes_sweep(device, strain_limit):
    # the README's sweep, coarse: stiffness x particle mass x dt at their extremes (the full sweep,
    # every decade and two damping ratios, found no divergent run either)
    for k, mass, dt in itertools.product([1e-3, 1e6], [1e-5, 10.0], [1e-3, 0.1]):
        sim = wc.Simulator(_light_cloth(k=k, mass=mass), integrator="xpbd", dt=dt, strain_limit=strain_limit,
                           device=device)
        sim.step(min(round(1.0 / dt), 100))
        x, v = sim.positions(), sim.velocities()
        # at most a free fall's 9.81 m/s and 4.9 m after 1 s (no ground): bounded
        assert np.all(np.isfinite(x)) and np.abs(v).max() < 10.0 and np.abs(x).max() < 5.0, (k, mass, dt)
