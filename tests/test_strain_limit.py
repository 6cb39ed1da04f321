"""Provot strain limiting against known answers: one spring held at (1 + tau) l0, pinned ends, the paper's cloth."""

import numpy as np
import pytest
from conftest import single_spring_scene, spring_material

import warp_cloth as wc


def test_table_i_cloth_hung_by_a_corner_respects_the_strain_bound(device, seed_hanging_scene):
    sim = wc.Simulator(seed_hanging_scene, dt=1.0e-3, strain_limit=0.1, device=device)
    result = sim.run(duration=2.0, fps=30)
    assert result.metrics["max_strain"] <= 0.1 + 1.0e-3
    assert result.metrics["steps"] == 2000


def test_table_i_cloth_without_strain_limiting_stretches_far_more(device, seed_hanging_scene):
    sim = wc.Simulator(seed_hanging_scene, dt=1.0e-3, strain_limit=None, device=device)
    result = sim.run(duration=2.0, fps=30)
    # the paper's reason for the correction: the soft Table I springs stretch many times over
    assert result.metrics["max_strain"] > 1.0
    assert result.metrics["lowest_z"] < 0.3


def test_one_pinned_end_does_not_move_and_the_free_end_stops_at_the_limit(device):
    scene, x0 = single_spring_scene(rest=0.5, stretch=0.5, k=0.0)
    sim = wc.Simulator(scene, dt=1.0e-3, strain_limit=0.1, device=device)
    sim.set_positions(x0)
    sim.step(1)
    x = sim.positions()
    assert np.array_equal(x[0], x0[0])
    assert x[1, 0] == pytest.approx(0.55, rel=1e-6)
    # velocity follows the correction: (0.55 - 1.0) / dt
    assert sim.velocities()[1, 0] == pytest.approx(-0.45 / 1.0e-3, rel=1e-4)


def test_two_pinned_ends_nothing_moves(device):
    # Pinned in the Scene, the spring never reaches the limiter (a spring with both ends pinned is left out
    # of the limit set) ...
    scene, x0 = single_spring_scene(rest=0.5, stretch=0.5)
    scene.pin([1])
    sim = wc.Simulator(scene, dt=1.0e-3, strain_limit=0.1, device=device)
    assert sim.model.limit_count == 0
    sim.set_positions(x0)
    sim.step(10)
    assert np.array_equal(sim.positions(), x0)


def test_ends_held_at_run_time_are_not_moved_by_the_limiter(device):
    # ... but one end held at run time (Control.inv_mass = 0, as a gripper holds a particle) keeps it in
    # the set: the limiter must see that neither end can move. Particles 0 (pinned) - 1 (held) - 2 (free),
    # both springs stretched to twice their 0.5 m; no spring force, no gravity.
    cloth = wc.Cloth([[0, 0, 0], [0.5, 0, 0], [1.0, 0, 0]], springs={"structural": [[0, 1], [1, 2]]},
                     masses=[0.1, 0.1, 0.1], material=spring_material(k=0.0))
    sim = wc.Simulator(wc.Scene(cloth, gravity=(0, 0, 0)).pin([0]), dt=1.0e-3, strain_limit=0.1, device=device)
    assert sim.model.limit_count == 2
    inv_mass = sim.control.inv_mass.numpy()
    inv_mass[1] = 0.0
    sim.control.inv_mass.assign(inv_mass)
    x0 = np.array([[0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]], dtype=np.float32)
    sim.set_positions(x0)
    sim.step(1)
    x = sim.positions()
    assert np.array_equal(x[:2], x0[:2])  # both ends of spring 0-1 stay, finite
    assert x[2, 0] == pytest.approx(1.55, rel=1e-6)  # the limiter did run: the free end is pulled to 1.1 l0
    sim.step(9)
    assert np.array_equal(sim.positions()[:2], x0[:2])
    assert np.all(np.isfinite(sim.positions()))


def test_equal_masses_share_the_correction(device):
    cloth = wc.Cloth([[0, 0, 0], [1.0, 0, 0]], springs={"structural": [[0, 1]]}, masses=[1.0, 1.0],
                     material=spring_material(k=0.0))
    sim = wc.Simulator(wc.Scene(cloth, gravity=(0, 0, 0)), dt=1.0e-3, strain_limit=0.1, device=device)
    sim.set_positions([[0, 0, 0], [2.0, 0, 0]])
    sim.step(1)
    np.testing.assert_allclose(sim.positions()[:, 0], [0.45, 1.55], rtol=1e-6)


def test_the_seed_hanging_experiment_settles_into_a_corner_hung_shape(device):
    from warp_cloth.experiments import seed_hanging_scene

    scene = seed_hanging_scene()
    sim = wc.Simulator(scene, dt=1.0e-3, strain_limit=0.1, device=device)
    result = sim.run(duration=4.0, fps=30)
    x = sim.positions()
    assert result.metrics["max_speed"] < 0.2  # at rest, as the paper's final configuration
    # hung by corner 0, the opposite corner ends lowest: below it by more than the rest diagonal
    # (gravity stretches it) and by at most 1.1 x the shortest spring path (4 shear + 5 structural)
    assert int(np.argmin(x[:, 2])) == scene.cloth.particle_count - 1
    drop = x[0, 2] - x[:, 2].min()
    shortest_path = 4 * np.hypot(0.08, 0.08) + 5 * 0.08
    assert np.hypot(9 * 0.08, 4 * 0.08) < drop <= 1.1 * shortest_path + 1e-3
