"""What the command line writes by default (files named after the scene) and the lookup loop:
a tiny dataset, a run's depth image and silhouette of the same task, and lookup naming its grasp."""

import numpy as np
import pytest

from warp_cloth import cli, dataset, vision

FAST = ["--duration", "0.1", "--device", "cpu", "--no-progress"]


def test_a_run_writes_a_usd_file_named_after_its_scene(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", "pinned", *FAST]) == 0
    assert (tmp_path / "pinned.usd").stat().st_size > 0 and not (tmp_path / "hang.usd").exists()
    assert cli.main(["run", *FAST]) == 0  # the main job (README: `warp-cloth run`) keeps its name
    assert (tmp_path / "hang.usd").stat().st_size > 0
    (tmp_path / "mine.toml").write_text('[cloth]\nkind = "grid"\nnx = 3\nny = 3\nspacing = 0.1\n')
    assert cli.main(["run", "mine.toml", *FAST]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.usd")) == ["hang.usd", "mine.usd", "pinned.usd"]


def test_the_bare_command_is_the_main_job():
    args = cli._parser().parse_args(["run"])
    assert (args.command, args.scene, args.out) == ("run", "hang", None)


TINY = """# a 6 x 4 cloth lifted 0.3 m by one corner
[cloth]
kind = "grid"
nx = 6
ny = 4
spacing = 0.05
plane = "xy"
material = "seed_table_i"

[task]
kind = "hang"
grasp = "{grasp}"
height = 0.3
speed = 0.6
hold = 0.3

[solver]
dt = 0.001
"""
# The dataset takes the scene's lift, speed, hold and dt as the run does: nothing more is said here.
SETTINGS = ["--device", "cpu", "--no-progress"]


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lookup")
    (folder / "tiny.toml").write_text(TINY.format(grasp="bottom_left"))
    assert cli.main(["dataset", str(folder / "tiny.toml"), "--grasp", "bottom_left,bottom_right,top_left,8",
                     "--out", str(folder / "db"), *SETTINGS]) == 0
    return folder


def test_a_run_s_depth_image_finds_its_grasp_in_a_dataset(database, capsys):
    scene = database / "run.toml"
    scene.write_text(TINY.format(grasp="top_left"))
    depth, mask = database / "obs.png", database / "mask.png"
    assert cli.main(["run", str(scene), "--out", str(database / "run.usd"), "--depth-out", str(depth),
                     "--silhouette-out", str(mask), *SETTINGS]) == 0
    observed = vision.read_png(depth)
    assert observed.shape == (240, 320) and observed.dtype != bool and (observed > 0).sum() > 100
    assert np.array_equal(vision.read_png(mask), observed > 0)
    capsys.readouterr()
    assert cli.main(["lookup", str(database / "db"), str(depth), "-k", "2"]) == 0
    first, second = capsys.readouterr().out.splitlines()
    assert first.startswith("1: grasp top_left,")
    assert float(first.split("distance ")[1].split()[0]) < 2e-3  # the same run, depth in whole millimetres
    assert float(second.split("distance ")[1].split()[0]) > 5 * float(first.split("distance ")[1].split()[0])
    found = dataset.lookup(database / "db", silhouette=vision.read_png(mask), k=1)
    assert found[0]["grasp"] == "top_left" and found[0]["distance"] < 1.0  # dissimilarity [%]


def test_camera_takes_a_database_s_camera_and_refuses_a_folder_without_one(database, tmp_path, capsys):
    out = tmp_path / "obs.png"
    argv = ["run", str(database / "tiny.toml"), "--out", str(tmp_path / "x.usd"), "--depth-out", str(out)]
    assert cli.main([*argv, "--camera", str(tmp_path), *SETTINGS]) == 1
    assert f"--camera {tmp_path}: no index.json there" in capsys.readouterr().err
    assert not out.exists()
    assert cli.main([*argv[:4], "--camera", str(database / "db"), *SETTINGS]) == 1  # no image to take it
    assert "--camera sets the camera of --depth-out or --silhouette-out" in capsys.readouterr().err
    assert cli.main(["run", "--depth-out", str(tmp_path / "obs.jpg"), *FAST]) == 1
    assert "--depth-out" in (err := capsys.readouterr().err) and "must end in .png" in err
