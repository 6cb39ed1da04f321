"""A solver's recorded plans replay only what they were recorded with: alternating dt values, and new
State objects, give bitwise the results of fresh solvers (on every device present)."""

import gc
import weakref

import numpy as np
import pytest

import warp_cloth as wc

DT_A, DT_B = 2.0e-3, 1.3e-3


def _scene(pin=(0, 6)):
    material = wc.Material(density=0.2, k_structural=5.0, k_shear=0.5, k_bending=0.05, d_structural=0.01,
                           d_shear=0.001, d_bending=0.0001, air_damping=0.05, thickness=0.002)
    cloth = wc.Cloth.grid(nx=7, ny=6, spacing=0.05, material=material, origin=(0, 0, 0.1), plane="xz")
    scene = wc.Scene(cloth, ground=True, ground_height=0.0, wind=(0.5, 1.0, 0.0))
    scene.pin(list(pin))
    return scene


# (integrator, options): every integrator, and both CG paths of implicit Euler (serial=False is
# warp.optim's CG, the CUDA path, whose matrix-free operator must be bound to its plan's dt).
CASES = [("symplectic_euler", {}), ("explicit_euler", {"serial": False}), ("rk4", {}),
         ("implicit_euler", {}), ("implicit_euler", {"serial": False}), ("xpbd", {"serial": False})]


def _solver(model, integrator, options):
    return wc.make_solver(model, integrator=integrator, strain_limit=0.1, **options)


@pytest.mark.parametrize(("integrator", "options"), CASES, ids=[f"{i}-{o}" for i, o in CASES])
def test_alternating_dt_on_one_solver_matches_a_fresh_solver_per_dt(device, integrator, options):
    scene = _scene()
    model = wc.Model.from_scenes([scene], device)
    control = model.control(scene.wind)
    shared = _solver(model, integrator, options)
    fresh = {DT_A: _solver(model, integrator, options), DT_B: _solver(model, integrator, options)}
    runs = {"shared": [model.state(), model.state()], "fresh": [model.state(), model.state()]}
    for k in range(40):
        dt = DT_A if k % 2 == 0 else DT_B
        for name, states in runs.items():
            solver = shared if name == "shared" else fresh[dt]
            solver.step(states[0], states[1], control, dt)
            states.reverse()
    x_shared, x_fresh = runs["shared"][0].x.numpy(), runs["fresh"][0].x.numpy()
    assert np.abs(x_fresh - scene.cloth.positions).max() > 1e-3  # the cloth moved
    np.testing.assert_array_equal(x_shared, x_fresh)
    np.testing.assert_array_equal(runs["shared"][0].v.numpy(), runs["fresh"][0].v.numpy())


def test_a_cached_plan_holds_its_states_and_control_so_their_ids_cannot_be_reused(device):
    # Plans were keyed by id(): once a State was dropped, CPython could give its id to a new State,
    # and the new one would replay the old plan into the old arrays. Keys now hold the objects.
    scene = _scene()
    model = wc.Model.from_scenes([scene], device)
    solver = _solver(model, "symplectic_euler", {})
    state_in, state_out, control = model.state(), model.state(), model.control(scene.wind)
    solver.step(state_in, state_out, control, DT_A)
    refs = [weakref.ref(obj) for obj in (state_in, state_out, control)]
    del state_in, state_out, control
    gc.collect()
    assert all(ref() is not None for ref in refs)
    # and a new pair of states gets a plan of its own: it is written
    a, b = model.state(), model.state()
    solver.step(a, b, model.control(scene.wind), DT_A)
    assert np.abs(b.x.numpy() - a.x.numpy()).max() > 0.0
