"""spring_kernel="lattice_tiles": the Euler lattice pass and the strain limiter from shared-memory tiles.

The tiled spring pass does the parallel lattice kernel's arithmetic in the same order, so on the
CPU its positions and velocities equal that kernel's bitwise; against the serial pass (each spring
once, sums in another order) they agree to float rounding; against a float64 numpy step written
here, to 1e-6. The tiled strain limiter applies the Model's colours in the same order as the
coloured launches, so with it the runs are equal too. Small patches (4 x 8, 4 x 4) make the
lattice span many blocks, so the halos are cut inside the cloth, across the worlds' seam, and at
lattice sizes that are no multiple of the patch.
"""

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth.kernels import integrate, tile_springs

K = {"structural": 40.0, "shear": 8.0, "bending": 2.0}
KD = {"structural": 0.05, "shear": 0.02, "bending": 0.01}
GRAVITY = np.array([0.0, -9.81, 0.0])
MASS = 0.01


def _scene(nx=13, ny=11, pins=(0, 12), ground=False):
    material = wc.Material(density=1.0, k_structural=K["structural"], k_shear=K["shear"], k_bending=K["bending"],
                           d_structural=KD["structural"], d_shear=KD["shear"], d_bending=KD["bending"],
                           air_damping=0.0, thickness=0.002)
    cloth = wc.Cloth.grid(nx=nx, ny=ny, spacing=0.05, material=material, plane="xy", particle_mass=MASS,
                          origin=(0.0, 0.0, 0.3))
    scene = wc.Scene(cloth, gravity=tuple(GRAVITY), ground=ground)
    scene.pin(list(pins))
    return scene


def _perturbed_states(model, seed=3):
    """Two States; the first's positions and velocities jittered (every spring stretched or squeezed)."""
    rng = np.random.default_rng(seed)
    state = model.state()
    x = state.x.numpy() + rng.normal(scale=0.004, size=(model.particle_count, 3))
    state.x.assign(x.astype(np.float32))
    state.v.assign(rng.normal(scale=0.05, size=(model.particle_count, 3)).astype(np.float32))
    return state, model.state()


def _numpy_step(scene, x, v, dt):
    """One symplectic Euler step of one world in float64: Hooke springs with damping, gravity, pins held."""
    cloth = scene.cloth
    force = np.zeros_like(x)
    for kind in ("structural", "shear", "bending"):
        pairs = cloth.springs[kind]
        d = x[pairs[:, 1]] - x[pairs[:, 0]]
        length = np.linalg.norm(d, axis=1, keepdims=True)
        direction = d / length
        dv = v[pairs[:, 1]] - v[pairs[:, 0]]
        f = direction * (K[kind] * (length - cloth.rest_lengths(kind)[:, None])
                         + KD[kind] * np.sum(dv * direction, axis=1, keepdims=True))
        np.add.at(force, pairs[:, 0], f)
        np.add.at(force, pairs[:, 1], -f)
    v1 = v + (force / MASS + GRAVITY) * dt
    v1[scene.pinned] = 0.0
    return x + v1 * dt, v1


def _tiled_step(model, state_in, state_out, control, dt, tile):
    tile_springs.integrate_euler_tiles(model.lattice_springs, model.particles, state_in.x, state_in.v,
                                       control.inputs, dt, 0, state_out.x, state_out.v, tile=tile)


@pytest.mark.parametrize("tile", [(4, 8, 16), tile_springs.DEFAULT_TILE])
def test_one_tiled_step_equals_the_lattice_kernel_and_a_numpy_step(tile):
    scene = _scene()
    model = wc.Model.from_scenes([scene, scene], "cpu")  # 22 rows: patches straddle the worlds' seam
    control = model.control(wind=(0.3, 0.0, 0.2))
    dt = 1.0e-3
    state, tiled = _perturbed_states(model)
    _tiled_step(model, state, tiled, control, dt, tile)
    lattice = model.state()
    integrate.integrate_euler(model.lattice_springs, model.particles, state.x, state.v, control.inputs, dt, 0,
                              lattice.x, lattice.v)
    np.testing.assert_array_equal(tiled.x.numpy(), lattice.x.numpy())
    np.testing.assert_array_equal(tiled.v.numpy(), lattice.v.numpy())
    n = scene.cloth.particle_count
    x0, v0 = state.x.numpy().astype(np.float64), state.v.numpy().astype(np.float64)
    for world in range(2):
        rows = slice(world * n, (world + 1) * n)
        x_ref, v_ref = _numpy_step(scene, x0[rows], v0[rows], dt)
        assert np.abs(v_ref - v0[rows]).max() > 0.05  # the springs act
        np.testing.assert_allclose(tiled.v.numpy()[rows], v_ref, atol=2e-5)
        np.testing.assert_allclose(tiled.x.numpy()[rows], x_ref, atol=1e-6)


def _run(scene, steps, worlds=2, limit_tile=None, stretch=1.0, **options):
    """Positions and velocities after ``steps`` steps from the rest shape scaled by ``stretch``."""
    model = wc.Model.from_scenes([scene] * worlds, "cpu")
    solver = wc.make_solver(model, **options)
    if limit_tile is not None:
        solver._tiled_limit.tile = limit_tile
    a, b = model.state(model.state().x.numpy() * stretch), model.state()
    control = model.control(wind=(1.0, 0.5, 0.0))
    for _ in range(steps):
        solver.step(a, b, control, 2.0e-3)
        a, b = b, a
    return a.x.numpy(), a.v.numpy(), solver


@pytest.mark.parametrize("strain_limit", [None, 0.01])
def test_lattice_tiles_solver_equals_the_lattice_solver(strain_limit):
    scene = _scene(ground=True)
    common = {"strain_limit": strain_limit, "strain_limit_iterations": 3}
    x, v, solver = _run(scene, 25, spring_kernel="lattice_tiles", **common)
    assert solver.tiles and (solver._tiled_limit is not None) == (strain_limit is not None)
    x_lattice, v_lattice, _ = _run(scene, 25, spring_kernel="lattice", serial=False, **common)
    np.testing.assert_array_equal(x, x_lattice)  # the same sums in the same order
    np.testing.assert_array_equal(v, v_lattice)
    x_serial, v_serial, _ = _run(scene, 25, spring_kernel="lattice", serial=True, **common)
    np.testing.assert_allclose(x, x_serial, atol=1e-6)  # each spring once: sums in another order
    np.testing.assert_allclose(v, v_serial, atol=1e-3)
    pinned = np.concatenate([scene.pinned, np.asarray(scene.pinned) + scene.cloth.particle_count])
    np.testing.assert_array_equal(x[pinned], np.tile(scene.cloth.positions[scene.pinned], (2, 1)))
    assert np.abs(x[: scene.cloth.particle_count] - scene.cloth.positions).max() > 0.005  # the cloth moved


def test_tiled_strain_limit_with_small_patches_equals_the_coloured_launches():
    # 40 x 30 in two worlds, patches 4 x 4 with a halo of 12: every halo is cut inside the cloth.
    scene = _scene(nx=40, ny=30, pins=(0, 39, 600))
    common = {"strain_limit": 0.002, "strain_limit_iterations": 2}
    # Stretched 2 % at the start: every spring is shortened, so a stale halo would show.
    common = {**common, "stretch": 1.02}
    x, v, solver = _run(scene, 3, limit_tile=(4, 4, 16), spring_kernel="lattice_tiles", **common)
    assert solver._tiled_limit.color_count <= 12
    x_ref, v_ref, _ = _run(scene, 3, spring_kernel="lattice", serial=False, **common)
    x_free, _, _ = _run(scene, 3, spring_kernel="lattice", serial=False, strain_limit=None, stretch=1.02)
    assert np.abs(x_ref - x_free).max() > 1e-4  # the limiter acted
    np.testing.assert_array_equal(x, x_ref)
    np.testing.assert_array_equal(v, v_ref)


def test_lattice_tiles_is_refused_where_it_does_not_apply():
    scene = _scene()
    model = wc.Model.from_scene(scene, "cpu")
    with pytest.raises(wc.ConfigurationError, match=r"lattice_tiles.*Euler spring pass.*'rk4'"):
        wc.make_solver(model, integrator="rk4", spring_kernel="lattice_tiles")
    with pytest.raises(wc.ConfigurationError, match=r"lattice_tiles.*parallel pass.*serial"):
        wc.make_solver(model, spring_kernel="lattice_tiles", serial=True)
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=0.1)
    cloth.springs["bending"] = cloth.springs["bending"][:0]
    with pytest.raises(wc.ConfigurationError, match=r"spring_kernel='lattice_tiles' needs a cloth built by Cloth"):
        wc.Simulator(wc.Scene(cloth), device="cpu", spring_kernel="lattice_tiles")
    solver = wc.make_solver(model, spring_kernel="lattice_tiles", strain_limit=0.1, strain_limit_iterations=8)
    names = solver.launch_names(model.state(), model.state(), model.control(), 1.0e-3)
    # one spring pass, one copy, one launch per sweep (the coloured path: a launch per colour and sweep)
    assert names == ["integrate_euler_tiled", "copy_positions"] + ["limit_strain_tiled"] * 8
    assert len(model.limit_color_starts) - 1 >= 8


def test_lattice_tiles_on_cuda_matches_the_lattice_kernel(device):
    scene = _scene(ground=True)
    sims = [wc.Simulator(scene, dt=2.0e-3, strain_limit=0.01, device=device, spring_kernel=kernel, serial=False)
            for kernel in ("lattice_tiles", "lattice")]
    for sim in sims:
        sim.step(40)
    assert np.abs(sims[1].positions() - scene.cloth.positions).max() > 1e-3  # the cloth moved
    np.testing.assert_allclose(sims[0].positions(), sims[1].positions(), atol=1e-5)
    np.testing.assert_allclose(sims[0].velocities(), sims[1].velocities(), atol=1e-3)
    if wp.get_device(device).is_cpu:  # on CUDA the compiler may contract the two kernels differently
        assert np.array_equal(sims[0].positions(), sims[1].positions())


@pytest.mark.parametrize("build", ["fast_math_springs", "limiter_halo_13"])
def test_other_tile_builds_compile_for_cuda(build):
    # A 512 x 512 lattice gets 13 colours (a halo of 13); fast math is the Simulator's fast_math option.
    from warp_cloth.kernels import tile_strain_limit

    kernel = tile_springs.tile_kernel(16, 32, fast_math=True) if build == "fast_math_springs" \
        else tile_strain_limit.sweep_kernel(32, 32, 13)
    paths = wp.compile_aot_module(kernel.module, arch=90)  # into the kernel cache: rebuilt when changed
    assert paths and all(path.stat().st_size > 0 for path in paths)
