"""Particle-triangle self-contact inside wc.diff: the loss is the Simulator's run with triangle contact,
a layer that falls between another's particles is held by it (particle pairs alone let it through),
the gradients match central finite differences, and the closest point's derivative is each region's
projection (a known answer)."""

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth.kernels import diff_triangles

DT = 1e-3


def material(thickness=0.01, k_structural=2.0):
    return wc.Material(density=0.2, k_structural=k_structural, k_shear=0.2, k_bending=0.02, d_structural=0.02,
                       d_shear=0.002, d_bending=0.0005, air_damping=0.3, thickness=thickness)


def offset_fold():
    """A 4 x 6 sheet (3 cm lattice, 1 cm collision thickness) folded over itself, its top layer shifted
    half a lattice step in x and y (its particles above the bottom layer's quad centres, 2.2 cm from
    any bottom particle) 0.6 thicknesses up, sliding; on a frictionless floor."""
    cloth = wc.Cloth.grid(nx=4, ny=6, spacing=0.03, material=material(), plane="xy")
    rest = cloth.positions.astype(np.float64)
    top = rest[:, 1] > 0.5 * rest[:, 1].max()
    folded = rest.copy()
    folded[top, 1] = rest[:, 1].max() - rest[top, 1] + 0.015
    folded[top, 0] += 0.015
    folded[top, 2] = 0.006
    folded[:, 2] += 0.005
    cloth.positions = folded.astype(np.float32)
    velocities = np.zeros_like(folded)
    velocities[top] = [0.3, 0.1, -0.05]
    return wc.Scene(cloth, ground=True, ground_friction=0.0), velocities


def two_sheets(stretch=1.0, k_structural=2.0):
    """A 2 x 2 sheet (9 cm^2) lying 0.6 collision thicknesses above a 3 x 3 one, its particles over the
    bottom quads at (0.25, 0.35) of a step from a corner (1.3 cm from any bottom particle, beyond the
    1 cm thickness), sliding slowly; apart in the rest shape (no rest exclusion between them)."""
    mat = material(k_structural=k_structural)
    bottom = wc.Cloth.grid(nx=3, ny=3, spacing=0.03, material=mat, plane="xy")
    top = wc.Cloth.grid(nx=2, ny=2, spacing=0.03, material=mat, plane="xy")
    nb = bottom.particle_count
    rest = np.concatenate([bottom.rest_positions, top.rest_positions + [0.0, 0.0, 0.1]])
    springs = {t: np.concatenate([bottom.springs[t], top.springs[t] + nb]) for t in bottom.springs}
    cloth = wc.Cloth(rest, springs=springs, material=mat, faces=np.concatenate([bottom.faces, top.faces + nb]))
    start = rest.copy()
    centre = top.rest_positions.mean(axis=0)
    start[nb:] = centre + stretch * (top.rest_positions - centre) + [0.0075, 0.0105, 0.006]
    start[:, 2] += 0.005
    cloth.positions = start.astype(np.float32)
    velocities = np.zeros_like(start)
    velocities[nb:] = [0.05, 0.02, -0.05]
    return wc.Scene(cloth, ground=True, ground_friction=0.0), velocities


def mean_squared(x, target) -> float:
    return float(np.mean(np.sum((np.asarray(x, dtype=np.float64) - target) ** 2, axis=1)))


def simulator_run(scene, velocities, device, steps=40, **contact):
    sim = wc.Simulator(scene, dt=DT, strain_limit=0.1, device=device, self_collision=True, **contact)
    sim.set_velocities(velocities)
    sim.step(steps)
    return sim


def test_a_folded_sheet_is_the_simulators_run_with_triangle_contact(device):
    scene, velocities = offset_fold()
    sim = simulator_run(scene, velocities, device)  # self_collision_triangles="auto": on (edges > thickness)
    assert sim.contacts.use_triangles
    target = scene.cloth.positions + np.array([0.02, 0.0, 0.01])
    run = {"duration": 0.04, "dt": DT, "device": device, "initial_velocities": velocities, "self_collision": True}
    value, _ = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(target), "density", **run)
    assert value == pytest.approx(mean_squared(sim.positions(), target), rel=1e-5)
    # Every particle where the Simulator put it (to float rounding: 1e-6 m).
    apart, _ = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(sim.positions()), "density", **run)
    assert apart < 1e-12
    pairs_only, _ = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(target), "density",
                                           self_collision_triangles=False, **run)
    assert abs(pairs_only - value) > 0.1 * value  # the triangles change this run


def test_triangles_hold_a_layer_that_particle_pairs_let_through():
    scene, velocities = two_sheets()
    target = scene.cloth.positions + np.array([0.02, 0.0, 0.01])
    run = {"duration": 0.04, "dt": DT, "device": "cpu", "initial_velocities": velocities}
    sim = simulator_run(scene, velocities, "cpu", self_collision_triangles=True)
    held, _ = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(target), "density", self_collision=True,
                                     self_collision_triangles=True, **run)
    assert held == pytest.approx(mean_squared(sim.positions(), target), rel=1e-5)
    x = sim.positions()
    # Known answer: the top sheet rests one collision thickness (1 cm) above the bottom one, which lies
    # on the floor at half a thickness; with particle pairs only it falls through onto the floor.
    assert x[9:, 2] == pytest.approx(0.015, abs=5e-4)
    through = simulator_run(scene, velocities, "cpu", self_collision_triangles=False).positions()
    assert through[9:, 2] == pytest.approx(0.005, abs=1e-4)
    pairs_only, _ = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(target), "density", self_collision=True,
                                           self_collision_triangles=False, **run)
    assert pairs_only == pytest.approx(mean_squared(through, target), rel=1e-5)
    assert abs(pairs_only - held) > 0.05 * held


@pytest.mark.parametrize("name", ["initial_velocities", "k_structural"])
def test_triangle_contact_gradients_match_finite_differences(name):
    # The bottom sheet's final place as the loss, the top sheet's start velocities and (stretched, its springs
    # pull) its stiffness as the parameters: only the contact between the sheets (friction) connects them.
    scene, velocities = two_sheets(stretch=1.05)
    bottom = list(range(9))
    loss = wc.diff.PositionLoss(scene.cloth.positions[bottom] + np.array([0.01, 0.005, 0.0]), particles=bottom)
    run = {"duration": 0.04, "dt": DT, "device": "cpu", "self_collision": True, "self_collision_triangles": True}
    _, grads = wc.diff.value_and_grad(scene, loss, name, initial_velocities=velocities, **run)
    _, without = wc.diff.value_and_grad(scene, loss, name, initial_velocities=velocities,
                                        **{**run, "self_collision_triangles": False})
    direction = np.zeros_like(velocities)
    direction[9:] = np.random.default_rng(2).normal(size=(4, 3))  # the top sheet's

    def along(g):
        return float(np.sum(g * direction)) if name == "initial_velocities" else g

    def loss_at(h):
        if name == "k_structural":
            changed, _ = two_sheets(stretch=1.05, k_structural=2.0 + h)
            return wc.diff.value_and_grad(changed, loss, "density", initial_velocities=velocities, **run)[0]
        return wc.diff.value_and_grad(scene, loss, "density", initial_velocities=velocities + h * direction,
                                      **run)[0]

    analytic = along(grads[name])
    assert along(without[name]) == 0.0 and analytic != 0.0  # particle pairs never touch: the triangles carry it
    h = 3e-3 if name == "initial_velocities" else 6e-3
    assert (loss_at(h) - loss_at(-h)) / (2.0 * h) == pytest.approx(analytic, rel=1e-2)


@wp.kernel
def _closest_point(p: wp.array(dtype=wp.vec3), a: wp.vec3, b: wp.vec3, c: wp.vec3, out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    w = diff_triangles.closest_weights(p[i], a, b, c)
    out[i] = w[0] * a + w[1] * b + w[2] * c


def test_the_closest_points_derivative_is_its_regions_projection():
    a, b, c = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    lift = np.array([0.0, 0.0, 0.3])
    # Points over the face, beyond an edge (ab, bc, ca) and beyond a corner (a, b, c), lifted off the plane.
    points = np.array([[0.2, 0.3, 0], [0.5, -0.4, 0], [0.8, 0.7, 0], [-0.3, 0.5, 0], [-0.2, -0.3, 0], [1.4, -0.2, 0],
                       [-0.1, 1.5, 0]]) + lift
    z, ex, diagonal, ey = np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([-1.0, 1.0, 0]) / np.sqrt(2), \
        np.array([0, 1.0, 0])
    projections = [np.eye(3) - np.outer(z, z), np.outer(ex, ex), np.outer(diagonal, diagonal), np.outer(ey, ey),
                   np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))]
    closest = [[0.2, 0.3, 0], [0.5, 0, 0], [0.55, 0.45, 0], [0, 0.5, 0], a, b, c]
    p = wp.array(points, dtype=wp.vec3, device="cpu", requires_grad=True)
    out = wp.zeros(len(points), dtype=wp.vec3, device="cpu", requires_grad=True)
    jacobians = np.zeros((len(points), 3, 3))
    for row in range(3):
        tape = wp.Tape()
        with tape:
            wp.launch(_closest_point, len(points), [p, wp.vec3(*a), wp.vec3(*b), wp.vec3(*c)], [out], device="cpu")
        seed = np.zeros((len(points), 3), dtype=np.float32)
        seed[:, row] = 1.0
        tape.backward(grads={out: wp.array(seed, dtype=wp.vec3, device="cpu")})
        jacobians[:, row, :] = p.grad.numpy()
        tape.zero()
    np.testing.assert_allclose(out.numpy(), np.asarray(closest, dtype=float), atol=1e-6)
    for k, projection in enumerate(projections):
        np.testing.assert_allclose(jacobians[k], projection, atol=1e-6, err_msg=f"point {k}")


def test_checkpointing_with_triangle_contact_changes_nothing():
    scene, velocities = two_sheets(stretch=1.05)
    loss = wc.diff.PositionLoss(scene.cloth.positions + 0.01, times=[0.01, 0.02])
    run = {"duration": 0.02, "dt": DT, "device": "cpu", "initial_velocities": velocities, "self_collision": True,
           "self_collision_iterations": 2}
    names = ["initial_velocities", "k_structural"]
    value, grads = wc.diff.value_and_grad(scene, loss, names, **run)
    again, again_grads = wc.diff.value_and_grad(scene, loss, names, checkpoint_every=7, **run)
    assert again == value
    for name in names:
        assert np.array_equal(again_grads[name], grads[name]), name


@pytest.mark.parametrize("change, words", [
    ({"self_collision_triangles": "yes"}, ["self_collision_triangles", "auto", "'yes'"]),
    ({"self_collision_triangles": 1}, ["self_collision_triangles", "True, False"]),
])
def test_bad_triangle_options_are_named(change, words):
    scene, _ = two_sheets()
    with pytest.raises(wc.ConfigurationError) as error:
        wc.diff.value_and_grad(scene, wc.diff.PositionLoss(scene.cloth.positions), "density", duration=0.01, dt=DT,
                               device="cpu", self_collision=True, **change)
    assert all(word in str(error.value) for word in words), str(error.value)


def test_a_cloth_without_faces_or_too_many_candidates_is_refused():
    bare = wc.Cloth.grid(nx=3, ny=3, spacing=0.03, material=material(), plane="xy")
    bare = wc.Cloth(bare.rest_positions, springs=bare.springs, material=bare.material, masses=bare.masses)  # no faces
    run = {"duration": 0.01, "dt": DT, "device": "cpu", "self_collision": True}
    with pytest.raises(wc.ConfigurationError, match="self_collision_triangles=True needs a cloth with faces"):
        wc.diff.value_and_grad(wc.Scene(bare), wc.diff.PositionLoss(bare.positions), "density",
                               self_collision_triangles=True, **run)
    # "auto" without faces: particle pairs only, as the Simulator does.
    wc.diff.value_and_grad(wc.Scene(bare), wc.diff.PositionLoss(bare.positions), "density", **run)
    big = wc.Cloth.grid(nx=40, ny=40, spacing=0.01, material=material(thickness=0.002), plane="xy")
    with pytest.raises(wc.ConfigurationError, match=r"4,867,200 particle-triangle.*self_collision_triangles=False"):
        wc.diff.memory_estimate(wc.Scene(big), duration=0.01, dt=DT, self_collision=True)
