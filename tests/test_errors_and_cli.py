"""Errors at the boundary (bad scenes, steps, devices, divergence) and the command line's runs and messages."""

import json
import math

import numpy as np
import pytest
from conftest import spring_material

import warp_cloth as wc
from warp_cloth import cli


def _scene():
    return wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1))


@pytest.mark.parametrize(
    ("make", "argument"),
    [
        (lambda: wc.Simulator(_scene(), dt=0.0, device="cpu"), "dt"),
        (lambda: wc.Simulator(_scene(), dt=-1e-3, device="cpu"), "dt"),
        (lambda: wc.Simulator(_scene(), dt=math.nan, device="cpu"), "dt"),
        (lambda: wc.Simulator(_scene(), integrator="verlet", device="cpu"), "integrator"),
        (lambda: wc.Simulator(_scene(), strain_limit=-0.1, device="cpu"), "strain_limit"),
        (lambda: wc.Simulator(_scene(), strain_limit_iterations=0, device="cpu"), "strain_limit_iterations"),
        (lambda: wc.Cloth.grid(nx=1, ny=5, spacing=0.1), "nx"),
        (lambda: wc.Cloth.grid(nx=5, ny=1, spacing=0.1), "ny"),
        (lambda: wc.Cloth.grid(nx=3, ny=3, spacing=0.0), "spacing"),
        (lambda: wc.Cloth.grid(nx=3, ny=3, spacing=-0.1), "spacing"),
        (lambda: wc.Cloth.grid(nx=3, ny=3, spacing=0.1, plane="ab"), "plane"),
        (lambda: wc.Cloth.grid(nx=3, ny=3, spacing=0.1, particle_mass=0.0), "particle_mass"),
        (lambda: wc.Cloth([[0, 0, 0], [1, 0, 0]], springs={}, masses=[1.0, -1.0]), "masses"),
        (lambda: wc.Cloth([[0, 0, 0], [1, 0, math.nan]], springs={}), "positions"),
        (lambda: wc.Cloth([[0, 0, 0], [1, 0, 0]], springs={"structural": [[0, 2]]}), "springs"),
        (lambda: wc.Cloth([[0, 0, 0], [1, 0, 0]], springs={"elastic": [[0, 1]]}), "springs"),
        (lambda: _scene().pin([9]), "pin indices"),
        (lambda: _scene().pin([-1]), "pin indices"),
        (lambda: wc.Material(density=0.0, k_structural=1, k_shear=1, k_bending=1, d_structural=0,
                             d_shear=0, d_bending=0), "density"),
        (lambda: spring_material(k=-1.0), "k_structural"),
        (lambda: wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1), gravity=(0, 0, math.inf)), "gravity"),
        (lambda: wc.Simulator(_scene(), device="cpu").set_positions(np.full((9, 3), np.nan)), "positions"),
        (lambda: wc.Simulator(_scene(), device="cpu").set_positions(np.zeros((4, 3))), "positions"),
        (lambda: wc.Simulator(_scene(), device="cpu").run(duration=0.0), "duration"),
        (lambda: wc.Simulator(_scene(), device="cpu").step(-1), "substeps"),
    ],
)
def test_bad_arguments_raise_a_value_error_naming_the_argument(make, argument):
    with pytest.raises(ValueError, match=argument) as info:
        make()
    assert isinstance(info.value, wc.WarpClothError)


def test_divergence_is_reported_with_step_particle_and_a_stable_dt():
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=0.05, particle_mass=1e-3, material=spring_material(k=1.0e4))
    scene = wc.Scene(cloth)
    scene.pin([0])
    dt = 0.01
    with pytest.raises(ValueError, match="stable step"):
        wc.Simulator(scene, dt=dt, strain_limit=None, device="cpu")  # refused before running
    sim = wc.Simulator(scene, dt=dt, strain_limit=None, device="cpu", force=True)
    with pytest.raises(wc.SimulationDiverged) as info:
        sim.run(duration=1.0, fps=30)
    error = info.value
    assert 0 < error.step <= 1000 and error.time == pytest.approx(error.step * dt)
    assert 0 <= error.particle < cloth.particle_count
    assert error.suggested_dt < sim.stable_dt() < dt
    assert "try dt" in str(error) and f"particle {error.particle}" in str(error)
    # the suggested step really is stable
    stable = wc.Simulator(scene, dt=error.suggested_dt, strain_limit=None, device="cpu")
    stable.set_positions(cloth.positions + np.float32(0.01))
    stable.run(duration=0.2, fps=30)
    assert np.all(np.isfinite(stable.positions()))


def test_cli_runs_the_hanging_experiment_and_writes_usd_and_json(tmp_path, capsys):
    out, metrics_path = tmp_path / "hang.usd", tmp_path / "m.json"
    code = cli.main(["run", "--out", str(out), "--duration", "0.2", "--json", str(metrics_path), "--no-progress",
                     "--device", "cpu"])
    assert code == 0
    assert out.stat().st_size > 0
    metrics = json.loads(metrics_path.read_text())
    assert metrics["steps"] == 200 and metrics["particles"] == 50 and metrics["max_strain"] <= 0.101
    assert "max strain" in capsys.readouterr().out


def test_cli_reports_bad_options_without_a_traceback(tmp_path, capsys):
    code = cli.main(["run", "--out", str(tmp_path / "x.usd"), "--dt", "-1", "--no-progress", "--device", "cpu"])
    assert code == 1
    assert "dt must be > 0" in capsys.readouterr().err
    code = cli.main(["run", "--out", str(tmp_path / "missing" / "x.usd"), "--no-progress", "--device", "cpu"])
    assert code == 1


def test_cli_help_explains_each_option(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    text = capsys.readouterr().out
    for option in ("--out", "--duration", "--fps", "--dt", "--integrator", "--strain-limit", "--device", "--json"):
        assert option in text


def test_cli_lists_scenes_and_runs_a_robot_task(tmp_path, capsys):
    assert cli.main(["scenes"]) == 0
    listing = capsys.readouterr().out
    for scene in ("hang", "pinned", "shirt", "pants", "towel", "spread", "fold"):
        assert scene in listing
    out, metrics_path = tmp_path / "spread.usd", tmp_path / "m.json"
    assert cli.main(["run", "spread", "--out", str(out), "--json", str(metrics_path), "--no-progress",
                     "--device", "cpu"]) == 0
    metrics = json.loads(metrics_path.read_text())
    assert metrics["coverage"] > 0.8
    from pxr import Usd

    stage = Usd.Stage.Open(str(out))
    assert stage.GetPrimAtPath("/World/UR5_0") and stage.GetPrimAtPath("/World/UR5_1")  # both arms
