"""TOML scene files: the built-ins reproduce the Python scenes; bad files say what is wrong."""

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth import cli
from warp_cloth.experiments import seed_hanging_scene
from warp_cloth.scenefile import builtin_scene_files, load_scene_file


def test_the_pinned_scene_file_is_the_seed_experiment():
    from_file = load_scene_file("pinned")
    a = wc.Simulator(from_file.scene, device="cpu", **from_file.solver)
    b = wc.Simulator(seed_hanging_scene(), dt=1e-3, strain_limit=0.1, device="cpu")
    a.step(300)
    b.step(300)
    assert np.array_equal(a.positions(), b.positions())
    assert from_file.run == {"duration": 4.0, "fps": 30.0}


def test_the_default_hang_is_the_seed_cloth_lifted_clear_by_a_ur5():
    scene_file = load_scene_file(builtin_scene_files()["hang"])
    assert scene_file.scene.cloth.particle_count == 50
    solver = dict(scene_file.solver)
    result = scene_file.task.run(dt=solver.pop("dt"), device="cpu", **solver)
    m = result.metrics
    assert m["cleared_table"] is True and m["max_strain"] <= 0.1 + 1e-3
    # hung by a corner: about one (limited) diagonal of the 0.72 m x 0.32 m cloth tall
    assert np.hypot(0.72, 0.32) < m["hang_height"] <= 1.1 * (4 * np.hypot(0.08, 0.08) + 5 * 0.08) + 1e-3


def test_every_built_in_scene_file_loads():
    files = builtin_scene_files()
    assert {"hang", "pinned", "towel", "shirt", "pants", "spread", "fold"} <= set(files)
    for path in files.values():
        loaded = load_scene_file(path)
        assert loaded.scene.cloth.particle_count > 0


@pytest.mark.parametrize(("text", "message"), [
    ("[cloth]\nkind = 'grid'\nnx = 3\nny = 3\nspacing = 0.1\ncolour = 'red'\n", r"unknown key\(s\) \['colour'\]"),
    ("[cloth]\nkind = 'grid'\nnx = 3\nny = 3\nspacing = 0.1\n[physics]\n", "unknown key.*top level"),
    ("[cloth]\nkind = 'felt'\n", "kind must be one of"),
    ("[cloth]\nkind = 'towel'\nmaterial = 'tweed'\n", "not a preset"),
    ("[world]\nground = true\n", "no \\[cloth\\]"),
    ("[cloth\nkind = 'towel'\n", "not valid TOML"),
    ("[cloth]\nkind = 'grid'\nnx = 1\nny = 3\nspacing = 0.1\n", "nx must be >= 2"),
    ("[cloth]\nkind = 'towel'\n[world]\npins = ['collar']\n", "no point named 'collar'"),
    ("[cloth]\nkind = 'towel'\n[task]\nkind = 'hang'\nlift = 1\n", r"unknown key\(s\) \['lift'\] in \[task \(hang\)\]"),
])
def test_a_bad_scene_file_says_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_scene_file(path)


def test_cli_shows_and_runs_a_scene_file(tmp_path, capsys):
    assert cli.main(["scenes", "--show", "pinned"]) == 0
    text = capsys.readouterr().out
    assert "[cloth]" in text and "seed_table_i" in text
    path = tmp_path / "mine.toml"
    path.write_text(text.replace("duration = 4.0", "duration = 0.2"))
    out = tmp_path / "mine.usd"
    assert cli.main(["run", str(path), "--out", str(out), "--no-progress", "--device", "cpu"]) == 0
    assert out.stat().st_size > 0
    assert cli.main(["run", "nonsense", "--no-progress"]) == 1


def test_a_scene_file_can_place_the_robots(tmp_path):
    text = load_scene_file("hang").source
    from pathlib import Path

    source = Path(text).read_text()
    moved = source.replace("arm_height = 0.4", "bases = [[0.72, -0.35, 1.1, 0.0]]")
    path = tmp_path / "placed.toml"
    path.write_text(moved)
    scene_file = load_scene_file(path)
    base = scene_file.task.scene.grippers[0].arm.base
    np.testing.assert_allclose(base[:3, 3], [0.72, -0.35, 1.1])
    path.write_text(source.replace("arm_height = 0.4", "bases = [[0.0, 0.0]]"))
    with pytest.raises(ValueError, match="arm base must be"):
        load_scene_file(path)


def test_a_scene_file_picks_the_triangle_search(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text("[cloth]\nkind = 'grid'\nnx = 4\nny = 3\nspacing = 0.05\n"
                    "[solver]\ndt = 'auto'\nself_collision = true\nself_collision_triangles = true\n"
                    "self_collision_triangle_search = 'bvh'\n")
    loaded = load_scene_file(path)
    sim = wc.Simulator(loaded.scene, device="cpu", **loaded.solver)
    assert sim.contacts.triangle_search == "bvh" and sim.contacts.bvh is not None
