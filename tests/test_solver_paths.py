"""The spring passes (lattice/CSR, serial/parallel) are the same physics; CUDA agrees with the CPU."""

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc


def _windy_hanging_scene():
    material = wc.Material(density=0.2, k_structural=5.0, k_shear=0.5, k_bending=0.05, d_structural=0.01,
                           d_shear=0.001, d_bending=0.0001, air_damping=0.05, thickness=0.002)
    cloth = wc.Cloth.grid(nx=7, ny=6, spacing=0.05, material=material, origin=(0, 0, 0.3), plane="xz")
    scene = wc.Scene(cloth, ground=True, ground_height=0.0, wind=(0.5, 1.0, 0.0))
    scene.pin([0, 6])
    return scene


def _run(scene, steps=400, **options):
    sim = wc.Simulator(scene, dt=2.0e-3, strain_limit=0.1, **options)
    sim.step(steps)
    return sim.positions(), sim.velocities()


@pytest.mark.parametrize(("spring_kernel", "serial"), [("lattice", False), ("csr", True), ("csr", False)])
def test_every_spring_pass_matches_the_serial_lattice_pass(device, spring_kernel, serial):
    scene = _windy_hanging_scene()
    x_ref, v_ref = _run(scene, device=device, spring_kernel="lattice", serial=True)
    x, v = _run(scene, device=device, spring_kernel=spring_kernel, serial=serial)
    assert np.abs(x_ref - scene.cloth.positions).max() > 0.02  # the cloth moved
    np.testing.assert_allclose(x, x_ref, atol=1e-4)
    np.testing.assert_allclose(v, v_ref, atol=1e-2)


def test_fast_math_and_lean_launch_variants_run_on_the_cpu():
    # fast_math changes only the CUDA build; the lean (no grid-stride) launch is the same arithmetic.
    scene = _windy_hanging_scene()
    x_ref, _ = _run(scene, steps=100, device="cpu", serial=False)
    model = wc.Model.from_scenes([scene], "cpu")
    solver = wc.make_solver(model, strain_limit=0.1, serial=False, fast_math=True, grid_stride=False)
    states = [model.state() for _ in range(2)]
    control = model.control(scene.wind)
    assert solver.launch_names(states[0], states[1], control, 2.0e-3)[0].endswith("_fast_math_lean")
    for _ in range(100):
        solver.step(states[0], states[1], control, 2.0e-3)
        states.reverse()
    np.testing.assert_array_equal(states[0].x.numpy(), x_ref)


def test_euler_only_switches_are_refused_for_other_integrators():
    with pytest.raises(wc.ConfigurationError, match="Euler spring pass only"):
        wc.Simulator(_windy_hanging_scene(), integrator="rk4", fast_math=True)


def test_serial_cpu_run_is_deterministic():
    scene = _windy_hanging_scene()
    a, _ = _run(scene, device="cpu")
    b, _ = _run(scene, device="cpu")
    assert np.array_equal(a, b)


def _cuda_devices():
    return [d.alias for d in wp.get_cuda_devices()] if wp.is_cuda_available() else []


@pytest.mark.cuda
@pytest.mark.parametrize(("spring_kernel", "fast_math"), [("lattice", False), ("lattice", True), ("csr", False)])
def test_cuda_matches_cpu(spring_kernel, fast_math):
    devices = _cuda_devices()
    assert devices, "no CUDA device: run the cuda tests on a GPU machine"
    scene = _windy_hanging_scene()
    x_cpu, v_cpu = _run(scene, device="cpu", spring_kernel=spring_kernel)
    for device in devices:
        x_gpu, v_gpu = _run(scene, device=device, spring_kernel=spring_kernel, fast_math=fast_math)
        np.testing.assert_allclose(x_gpu, x_cpu, atol=1e-4)
        np.testing.assert_allclose(v_gpu, v_cpu, atol=1e-2)


@pytest.mark.cuda
def test_cuda_graph_replay_matches_plain_launches_and_pins_hold():
    devices = _cuda_devices()
    assert devices, "no CUDA device: run the cuda tests on a GPU machine"
    scene = _windy_hanging_scene()
    graph = wc.Simulator(scene, dt=2.0e-3, device=devices[0], cuda_graph=True)
    plain = wc.Simulator(scene, dt=2.0e-3, device=devices[0], cuda_graph=False)
    for _ in range(5):
        graph.step(33)  # odd: the result alternates buffers
        plain.step(33)
    assert np.array_equal(graph.positions(), plain.positions())
    assert np.array_equal(graph.positions()[scene.pinned], scene.cloth.positions[scene.pinned])
    result = graph.run(duration=0.5, fps=30)
    assert result.metrics["max_strain"] <= 0.1 + 1e-3


def test_an_edited_lattice_falls_back_to_the_csr_pass(device):
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=0.1)
    cloth.springs["bending"] = cloth.springs["bending"][:0]  # a user removes the bending springs
    scene = wc.Scene(cloth)
    auto = wc.Simulator(scene, device=device)
    assert not auto.solver.use_lattice
    with pytest.raises(ValueError, match="spring_kernel='lattice'"):
        wc.Simulator(scene, device=device, spring_kernel="lattice")
    assert wc.Simulator(wc.Scene(wc.Cloth.grid(nx=4, ny=4, spacing=0.1)), device=device).solver.use_lattice


@pytest.mark.cuda
@pytest.mark.parametrize("integrator", ["rk4", "implicit_euler", "xpbd"])
def test_cuda_matches_cpu_for_rk4_implicit_euler_and_xpbd(integrator):
    devices = _cuda_devices()
    assert devices, "no CUDA device: run the cuda tests on a GPU machine"
    scene = _windy_hanging_scene()
    results = []
    for device in ("cpu", devices[0]):
        # solved tightly, so both devices' CG (their own implementations) reach the same answer
        sim = wc.Simulator(scene, integrator=integrator, dt=2.0e-3, strain_limit=0.1, device=device,
                           cg_tolerance=1e-7, cg_max_iterations=500)
        sim.step(200)
        results.append(sim.positions())
    np.testing.assert_allclose(results[1], results[0], atol=1e-3)


@pytest.mark.cuda
def test_cuda_runs_a_robot_task_like_the_cpu():
    """Grippers update pin velocities and inverse masses between graph replays."""
    devices = _cuda_devices()
    assert devices, "no CUDA device: run the cuda tests on a GPU machine"
    towel = wc.garments.towel(0.3, 0.3, 0.05, material=wc.materials.SEED_TABLE_I)
    slack = towel.positions * np.array([0.6, 1.0, 1.0], dtype=np.float32) + np.float32([0.06, 0.0, 0.0])
    results = []
    for device in ("cpu", devices[0]):
        task = wc.tasks.Spread(towel, start_positions=slack)
        results.append(task.run(dt=1e-3, device=device).metrics["coverage"])
    assert results[1] == pytest.approx(results[0], abs=0.02)
    assert results[1] > 0.8


@pytest.mark.parametrize("springs", ["LatticeSprings", "CsrSprings"])
@pytest.mark.parametrize(("fast_math", "grid_stride"), [(False, True), (True, True), (False, False), (True, False)])
def test_every_euler_build_compiles_for_cuda(springs, fast_math, grid_stride):
    # No GPU here: NVRTC still compiles each build (fast math, no grid-stride loop) for sm_90.
    from warp_cloth.kernels import forces, integrate, launch

    kernel = launch.variant(integrate.integrate_euler_parallel, {"springs": getattr(forces, springs)},
                            fast_math=fast_math, grid_stride=grid_stride)
    assert isinstance(kernel, wp.Kernel)
    paths = wp.compile_aot_module(kernel.module, arch=90)  # into the kernel cache: rebuilt when changed
    assert paths and all(path.stat().st_size > 0 for path in paths)
