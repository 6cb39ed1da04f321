"""XPBD: exact static springs, convergence to the force-based rest shape with iterations, stability, pins."""

import numpy as np
import pytest

import warp_cloth as wc

CLOTH_MATERIAL = wc.Material(density=0.2, k_structural=30.0, k_shear=3.0, k_bending=0.3, d_structural=0.2,
                             d_shear=0.02, d_bending=0.002, air_damping=0.5, thickness=0.002)


def hung_cloth(material=CLOTH_MATERIAL):
    cloth = wc.Cloth.grid(nx=8, ny=8, spacing=0.05, material=material, origin=(0, 0, 1.0), plane="xz")
    return wc.Scene(cloth).pin([0, 7])


def test_a_hanging_spring_stretches_by_m_g_over_k():
    material = wc.Material(density=1.0, k_structural=10.0, k_shear=10.0, k_bending=10.0, d_structural=0.5,
                           d_shear=0.0, d_bending=0.0, air_damping=0.0, thickness=0.002)
    cloth = wc.Cloth([[0, 0, 0], [0, 0, -0.5]], springs={"structural": [[0, 1]]}, masses=[0.1, 0.1],
                     material=material)
    sim = wc.Simulator(wc.Scene(cloth).pin([0]), integrator="xpbd", dt=1e-2, strain_limit=None, device="cpu")
    sim.run(10.0)
    assert -sim.positions()[1, 2] - 0.5 == pytest.approx(0.1 * 9.81 / 10.0, rel=1e-3)
    assert np.array_equal(sim.positions()[0], cloth.positions[0])


def test_more_iterations_converge_to_the_force_based_rest_shape():
    reference = wc.Simulator(hung_cloth(), dt=2e-4, strain_limit=None, device="cpu")
    reference.run(3.0)
    errors = []
    for iterations in (1, 4, 16, 64):
        sim = wc.Simulator(hung_cloth(), integrator="xpbd", dt=1 / 60, strain_limit=None, device="cpu",
                           xpbd_iterations=iterations)
        sim.run(3.0)
        errors.append(float(np.sqrt(((sim.positions() - reference.positions()) ** 2).sum(axis=1).mean())))
    assert errors == sorted(errors, reverse=True)  # one sweep leaves it too soft; more sweeps approach k
    assert errors[0] > 0.03 and errors[-1] < 2e-3


def test_xpbd_stays_bounded_at_a_frame_step_for_very_stiff_springs():
    stiff = wc.Material(density=0.2, k_structural=1e6, k_shear=1e5, k_bending=1e4, d_structural=10.0,
                        d_shear=1.0, d_bending=0.1, air_damping=0.3, thickness=0.002)
    sim = wc.Simulator(hung_cloth(stiff), integrator="xpbd", dt=1 / 30, strain_limit=None, device="cpu")
    assert sim.stable_dt() == float("inf")
    result = sim.run(2.0, fps=30)
    assert np.all(np.isfinite(sim.positions())) and result.metrics["max_speed"] < 1.0
    # Bounded, but 8 sweeps cannot make k = 1e6 rigid at 1/30 s: it stretches by 0.28 (measured);
    # forward-integrated springs that stiff would need dt below 1e-5 s.
    assert 0.1 < result.metrics["max_strain"] < 0.5


def test_the_colour_launches_equal_the_serial_sweep():
    runs = []
    for serial in (True, False):
        sim = wc.Simulator(hung_cloth(), integrator="xpbd", dt=1 / 120, device="cpu", serial=serial)
        sim.step(60)
        runs.append(sim.positions())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_xpbd_in_a_batch_matches_its_lone_run_to_the_bit():
    scenes = [hung_cloth(), hung_cloth()]
    batch = wc.Simulator(scenes, integrator="xpbd", dt=1 / 120, device="cpu")
    batch.set_velocities(np.tile([[0.0, 0.3, 0.0]], (2 * 64, 1)) * np.repeat([[0.0], [1.0]], 64, axis=0))
    batch.step(60)
    alone = wc.Simulator(hung_cloth(), integrator="xpbd", dt=1 / 120, device="cpu")
    alone.step(60)
    assert np.array_equal(batch.positions(0), alone.positions())
    assert not np.array_equal(batch.positions(1), alone.positions())
