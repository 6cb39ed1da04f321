"""Bad command lines, written by hand: each fails with a non-zero exit and one line on stderr in the command
line's own words (the flag named, no traceback unless --debug); output paths are refused before any simulation,
and a run whose every job failed exits non-zero."""

import errno
import time

import pytest
import warp as wp

from warp_cloth import cli

TINY = ('[cloth]\nkind = "grid"\nnx = 10\nny = 5\nspacing = 0.08\nmaterial = "seed_table_i"\nname = "towel"\n')
HANG = TINY + '[task]\nkind = "hang"\narm_height = 0.4\n'
STIFF = ('[cloth]\nkind = "grid"\nnx = 4\nny = 4\nspacing = 0.05\nparticle_mass = 0.001\n'
         "[cloth.material]\ndensity = 0.2\nk_structural = 1e4\nk_shear = 1e4\nk_bending = 1e4\n"
         "d_structural = 0.0\nd_shear = 0.0\nd_bending = 0.0\n"
         '[solver]\ndt = 0.01\nstrain_limit = "none"\nforce = true\n')
RUN = ["run", "{tiny}", "--device", "cpu", "--no-progress", "--duration", "0.05", "--out", "{tmp}/x.usd"]
SEARCH = ["search", "{hang}", "--device", "cpu", "--no-progress", "--duration", "0.05", "--out", "{tmp}/b.usd"]
DATASET = ["dataset", "{tiny}", "--device", "cpu", "--no-progress", "--grasp", "0", "--out", "{tmp}/db"]

CASES = [
    # run: the solver options' flags, each checked by its option's Spec
    (RUN + ["--dt", "auto2"], "--dt must be a number > 0 [s], or 'auto', got 'auto2'"),
    (RUN + ["--dt", "0"], "--dt must be > 0 [s], got 0"),
    (RUN + ["--dt", "-1"], "--dt must be > 0"),
    (RUN + ["--dt", "nan"], "--dt must be finite"),
    (RUN + ["--dt", "inf"], "--dt must be finite"),
    (RUN + ["--dt", ""], "--dt must be a number"),
    (RUN + ["--dt", "1ms"], "--dt must be a number"),
    (RUN + ["--dt", "5"], "Use --dt <= "),
    (RUN + ["--dt", "5"], "or --force to try anyway"),
    (RUN + ["--integrator", "verlet"], "--integrator must be one of 'symplectic_euler'"),
    (RUN + ["--integrator", "XPBD"], "--integrator must be one of"),
    (RUN + ["--strain-limit", "-1"], "--strain-limit must be > 0"),
    (RUN + ["--strain-limit", "off"], "--strain-limit must be a number > 0, or 'none', got 'off'"),
    (RUN + ["--strain-limit-iterations", "0"], "--strain-limit-iterations must be >= 1"),
    (RUN + ["--strain-limit-iterations", "2.5"], "--strain-limit-iterations must be an integer"),
    (RUN + ["--self-collision", "maybe"], "--self-collision must be true or false, got 'maybe'"),
    (RUN + ["--self-collision", "1"], "--self-collision must be true or false"),
    (RUN + ["--self-collision-friction", "-1"], "--self-collision-friction must be >= 0"),
    (RUN + ["--self-collision-triangles", "sometimes"], "--self-collision-triangles must be true or false"),
    (RUN + ["--self-collision-triangle-search", "octree"], "--self-collision-triangle-search must be one of"),
    (RUN + ["--collision-thickness", "0"], "--collision-thickness must be > 0"),
    (RUN + ["--cg-tolerance", "2"], "--cg-tolerance must be in (0, 1)"),
    (RUN + ["--cg-max-iterations", "0"], "--cg-max-iterations must be >= 1"),
    (RUN + ["--xpbd-iterations", "0"], "--xpbd-iterations must be >= 1"),
    (RUN + ["--xpbd-iterations", "many"], "--xpbd-iterations must be an integer"),
    (RUN + ["--max-speed", "0"], "--max-speed must be > 0 [m/s]"),
    (RUN + ["--max-distance", "-5"], "--max-distance must be > 0 [m]"),
    (RUN + ["--on-divergence", "ignore"], "--on-divergence must be one of 'raise', 'freeze'"),
    (RUN + ["--dt-safety", "2"], "--dt-safety must be in (0, 1]"),
    (RUN + ["--force", "yes"], "--force must be true or false"),
    (RUN + ["--spring-kernel", "dense"], "--spring-kernel must be one of"),
    (RUN + ["--cuda-graph", "no"], "--cuda-graph must be true or false"),
    (RUN + ["--set", "time.dt=abc"], "--set time.dt must be a number > 0 [s]"),
    (RUN + ["--set", "foo.bar=1"], "unknown option 'foo.bar'"),
    (RUN + ["--set", "time.dt"], "--set takes GROUP.FIELD=VALUE"),
    (RUN + ["--set", "=1"], "--set takes GROUP.FIELD=VALUE"),
    (RUN + ["--set", "xpbd=3"], "is an option group"),
    (RUN + ["--set", "strain_limiting.tau=-1"], "--set strain_limiting.tau must be > 0"),
    (RUN + ["--dt", "1e-3", "--set", "time.dt=2e-3"], "both set time.dt"),
    # run: the command's own flags
    (RUN + ["--duration", "-1"], "--duration must be > 0 [s], got -1"),
    (RUN + ["--duration", "0"], "--duration must be > 0 [s]"),
    (RUN + ["--duration", "abc"], "--duration must be a number > 0 [s], got 'abc'"),
    (RUN + ["--duration", "nan"], "--duration must be finite"),
    (RUN + ["--fps", "0"], "--fps must be > 0"),
    (RUN + ["--fps", "abc"], "--fps must be a number"),
    (RUN + ["--fps", "-30"], "--fps must be > 0"),
    (RUN + ["--spacing", "0"], "--spacing must be > 0 [m]"),
    (RUN + ["--spacing", "abc"], "--spacing must be a number > 0 [m]"),
    (RUN + ["--spacing", "-0.1"], "--spacing must be > 0"),
    (RUN + ["--layers", "3"], "argument --layers: invalid choice"),
    (RUN + ["--layers", "two"], "argument --layers"),
    (RUN + ["--garment", "sock"], "argument --garment: invalid choice"),
    (RUN + ["--bogus"], "unrecognized arguments: --bogus"),
    (RUN + ["--xpbd-iteratons", "3"], "did you mean '--xpbd-iterations'"),
    (RUN + ["--device", "tpu"], "--device 'tpu' is not available"),
    (["run", "nonsense", "--no-progress"], "unknown scene 'nonsense'"),
    (["run", "{tmp}/missing.toml", "--no-progress"], "missing.toml does not exist"),
    (["run", "{tmp}/folder.toml", "--no-progress"], "folder.toml is a directory"),
    (["run", "{tiny}", "--layers", "2", "--no-progress", "--out", "{tmp}/x.usd"], "--layers does not apply to a grid"),
    (["fly"], "argument command: invalid choice: 'fly'"),
    # output paths, checked before the run
    (RUN + ["--out", "{tmp}/missing/x.usd"], "--out {tmp}/missing/x.usd: folder {tmp}/missing does not exist"),
    (RUN + ["--out", "{tmp}"], "--out {tmp} is a directory"),
    (RUN + ["--out", "{tmp}/x.txt"], "--out {tmp}/x.txt must end in .usd, .usda, .usdc"),
    (RUN + ["--out", "/sys/x.usd"], "--out /sys/x.usd: folder /sys is not writable"),
    (RUN + ["--out", "{tmp}/plain.txt/x.usd"], "{tmp}/plain.txt is not a folder"),
    (RUN + ["--json", "{tmp}/missing/m.json"], "--json {tmp}/missing/m.json: folder {tmp}/missing does not exist"),
    (RUN + ["--json", "{tmp}"], "--json {tmp} is a directory"),
    (RUN + ["--json", "/proc/m.json"], "--json /proc/m.json: folder /proc is not writable"),
    # search
    (SEARCH + ["--metric", "foo"], "--metric foo is no metric of the hang task; the metrics: hang_height"),
    (SEARCH + ["--metric", "coverage"], "--metric coverage is no metric of the hang task"),
    (SEARCH + ["--metric", "max_strain"], "say whether --metric max_strain is better large or small: give "
                                          "--maximize or --minimize"),
    (SEARCH + ["--maximize", "--minimize"], "argument --minimize: not allowed with argument --maximize"),
    (SEARCH + ["--vary", "lift=1"], "--vary lift: the hang task has no option 'lift'; its options: arm_colliders"),
    (SEARCH + ["--vary", "kind=fold"], "--vary kind: the hang task has no option 'kind'"),
    (SEARCH + ["--vary", "speed=fast"], '--vary speed must be a number > 0 [m/s], got "fast"'),
    (SEARCH + ["--vary", "speed=0"], "--vary speed must be > 0 [m/s]"),
    (SEARCH + ["--vary", "speed"], "--vary takes KEY=V1,V2,..., got 'speed'"),
    (SEARCH + ["--vary", "=1"], "--vary takes KEY=V1,V2"),
    (SEARCH + ["--vary", "speed="], "--vary takes KEY=V1,V2"),
    (SEARCH + ["--vary", "table=round"], "--vary table must be one of 'plane', 'box'"),
    (SEARCH + ["--vary", "arm_colliders=1"], "--vary arm_colliders must be true or false"),
    (SEARCH + ["--vary", "speed=0.3", "--vary", "speed=0.5"], "--vary speed is given twice"),
    (SEARCH + ["--vary", "grasp=elbow"], "--vary grasp: no point named 'elbow'"),
    (SEARCH + ["--vary", "grasp=0", "--grasp", "1"], "--vary grasp is given twice"),
    (SEARCH + ["--grasp", "elbow"], "--grasp: no point named 'elbow' on cloth 'towel'"),
    (SEARCH + ["--grasp", "99"], "--grasp 99 is out of range: the cloth has 50 particles"),
    (SEARCH + ["--grasp", "-1"], "--grasp -1 is out of range"),
    (SEARCH + ["--grasp", "grid:x"], "--grasp grid:K needs an integer K, got 'grid:x'"),
    (SEARCH + ["--grasp", "grid:0"], "--grasp grid:K needs K >= 1"),
    (SEARCH + ["--grasp", ","], "--grasp ',' names no grasp point"),
    (SEARCH + ["--batch-size", "0"], "--batch-size must be >= 1"),
    (SEARCH + ["--batch-size", "abc"], "--batch-size must be an integer >= 1, got 'abc'"),
    (SEARCH + ["--batch-size", "2.5"], "--batch-size must be an integer"),
    (SEARCH + ["--top", "0"], "--top must be >= 1"),
    (SEARCH + ["--duration", "-1"], "--duration must be > 0"),
    (SEARCH + ["--dt", "fast"], "--dt must be a number > 0 [s], or 'auto'"),
    (SEARCH + ["--out", "{tmp}/missing/b.usd"], "--out {tmp}/missing/b.usd: folder {tmp}/missing does not exist"),
    (SEARCH + ["--out", "{tmp}/b.png"], "--out {tmp}/b.png must end in .usd"),
    (SEARCH + ["--json", "{tmp}/missing/r.json"], "--json {tmp}/missing/r.json: folder {tmp}/missing"),
    (SEARCH + ["--on-divergence", "freeze"], "unrecognized arguments: --on-divergence"),
    (SEARCH + ["--set", "divergence.policy=raise"], "--set divergence.policy does not apply here"),
    (["search", "{tiny}", "--no-progress"], "has no [task]: there is nothing to search over"),
    (["search", "{tmp}/missing.toml", "--no-progress"], "missing.toml does not exist"),
    # dataset
    (DATASET + ["--materials", "tweed"], "--materials tweed: tweed is no material preset; presets: cotton"),
    (DATASET + ["--materials", ","], "--materials ,: no name is no material preset"),
    (DATASET + ["--materials", "cotton,felt"], "felt is no material preset"),
    (DATASET + ["--height", "abc"], "--height must be a number [m], got 'abc'"),
    (DATASET + ["--height", "inf"], "--height must be finite"),
    (DATASET + ["--batch-size", "0"], "--batch-size must be >= 1"),
    (DATASET + ["--dt", "fast"], "--dt must be a number > 0 [s], or 'auto', got 'fast'"),
    (DATASET + ["--dt", "-0.1"], "--dt must be > 0"),
    (DATASET + ["--out", "{tmp}/plain.txt"], "--out {tmp}/plain.txt is a file, not a folder"),
    (DATASET + ["--out", "{tmp}/missing/db"], "--out {tmp}/missing/db: folder {tmp}/missing does not exist"),
    (DATASET + ["--out", "/sys/db"], "--out /sys/db: folder /sys is not writable"),
    (DATASET + ["--grasp", "elbow"], "--grasp: no point named 'elbow'"),
    (DATASET + ["--grasp", "50"], "--grasp 50 is out of range"),
    (DATASET + ["--grasp", "grid:-2"], "--grasp grid:K needs K >= 1"),
    (["dataset", "nonsense", "--out", "{tmp}/db", "--no-progress"], "scene file nonsense does not exist"),
    (["dataset", "{tmp}/bad.toml", "--out", "{tmp}/db", "--no-progress"], "[cloth] nx must be >= 2"),
    # lookup and scenes
    (["lookup", "{tmp}/one_entry_db", "{tmp}/missing.png"], "missing.png does not exist"),
    (["lookup", "{tmp}", "{tmp}/x.png", "-k", "0"], "-k must be >= 1"),
    (["lookup", "{tmp}", "{tmp}/x.png", "-k", "abc"], "-k must be an integer >= 1, got 'abc'"),
    (["lookup", "{tmp}"], "the following arguments are required: image"),
    (["envs", "--demo", "ClothFlaten", "--device", "cpu"], "no such environment; did you mean 'ClothFlatten'?"),
    (["envs", "--demo", "ClothDrop", "--garment", "pants"], "--garment pants: ClothDrop takes towel"),
    (["envs", "--garment", "pants"], "--garment needs --demo NAME"),
    # the database is checked before the image is read: its error is the likelier one to help
    (["lookup", "{tmp}", "{tmp}/tiny.toml"], "no database in"),
    (["scenes", "--show", "nope"], "--show nope: no such built-in scene; scenes: drape"),
    (["scenes", "--bogus"], "unrecognized arguments: --bogus"),
]


@pytest.fixture(scope="module", autouse=True)
def _warp_ready():
    wp.init()  # Warp's own start-up notes are printed now, not inside a test's captured stderr


def _argv(argv, tmp_path):
    (tmp_path / "tiny.toml").write_text(TINY)
    (tmp_path / "hang.toml").write_text(HANG)
    (tmp_path / "bad.toml").write_text(TINY.replace("nx = 10", "nx = 1"))
    (tmp_path / "plain.txt").write_text("not a folder")
    (tmp_path / "folder.toml").mkdir(exist_ok=True)
    # a database of one entry: lookup's image errors come after the database is found
    (tmp_path / "one_entry_db").mkdir(exist_ok=True)
    (tmp_path / "one_entry_db" / "a.npz").write_bytes(b"")
    (tmp_path / "one_entry_db" / "index.json").write_text('{"entries": [{"file": "a.npz"}]}')
    return [a.format(tmp=tmp_path, tiny=tmp_path / "tiny.toml", hang=tmp_path / "hang.toml") for a in argv]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    return err


@pytest.mark.parametrize(("argv", "message"), CASES, ids=[f"case{k}" for k in range(len(CASES))])
def test_a_bad_command_line_is_one_line_naming_the_flag(tmp_path, capsys, argv, message):
    start = time.perf_counter()
    code = cli.main(_argv(argv, tmp_path))
    err = _one_error_line(capsys)
    assert code in (1, 2)
    assert err.startswith("warp-cloth")
    assert message.format(tmp=tmp_path) in err
    for python_words in ("=True", "=False", "=None", 'dt="auto"', "maximize="):
        assert python_words not in err
    assert time.perf_counter() - start < 20.0  # refused before any simulating


def test_there_are_enough_hand_written_cases():
    assert len(CASES) >= 100 and len({tuple(a) for a, _ in CASES}) >= len(CASES) - 1


def test_debug_shows_the_traceback(tmp_path, capsys):
    assert cli.main(_argv(RUN + ["--dt", "-1", "--debug"], tmp_path)) == 1
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last)") and "ConfigurationError" in err
    assert err.splitlines()[-1] == "warp-cloth: error: --dt must be > 0 [s], got -1"
    assert cli.main(["--debug", *_argv(RUN + ["--dt", "-1"], tmp_path)]) == 1  # before the command too
    assert "Traceback" in capsys.readouterr().err


@pytest.mark.parametrize("out", ["{tmp}/missing/x.usd", "/sys/x.usd", "{tmp}"])
def test_an_unwritable_output_fails_before_simulating(tmp_path, capsys, monkeypatch, out):
    from warp_cloth import simulator

    def no_simulator(*args, **kwargs):
        raise AssertionError("a Simulator was built")

    monkeypatch.setattr(simulator.Simulator, "__init__", no_simulator)
    start = time.perf_counter()
    code = cli.main(_argv(["run", "hang", "--device", "cpu", "--no-progress", "--out", out], tmp_path))
    assert code == 1 and time.perf_counter() - start < 5.0
    assert "--out" in _one_error_line(capsys)


def test_a_full_disk_names_the_target_not_a_temporary_file(tmp_path, capsys, monkeypatch):
    from warp_cloth import _atomic, usd

    out, metrics = tmp_path / "x.usd", tmp_path / "m.json"
    temporary = tmp_path / ".x.k3j9q_2a.usd"

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(temporary))

    monkeypatch.setattr(usd, "write_cloth_usd", full)
    argv = _argv(["run", "{tiny}", "--device", "cpu", "--no-progress", "--duration", "0.05", "--out", str(out)],
                 tmp_path)
    assert cli.main(argv) == 1
    err = _one_error_line(capsys)
    assert err == f"warp-cloth: error: cannot write --out {out}: No space left on device\n"
    monkeypatch.undo()
    monkeypatch.setattr(_atomic, "write_text", lambda path, text: full())
    temporary = tmp_path / ".m.a8b7c6d5.json"
    assert cli.main([*argv, "--json", str(metrics)]) == 1
    assert _one_error_line(capsys) == f"warp-cloth: error: cannot write --json {metrics}: No space left on device\n"


def test_a_run_that_diverged_exits_non_zero(tmp_path, capsys):
    path = tmp_path / "stiff.toml"
    path.write_text(STIFF)
    argv = ["run", str(path), "--device", "cpu", "--no-progress", "--duration", "0.1", "--out", str(tmp_path / "s.usd")]
    assert cli.main(argv) == 1
    assert "simulation diverged" in _one_error_line(capsys)
    assert cli.main([*argv, "--on-divergence", "freeze"]) == 1  # the one world froze: the run failed
    assert _one_error_line(capsys).startswith("warp-cloth: error: the run failed: simulation diverged")


def test_a_search_and_a_dataset_whose_every_job_failed_exit_non_zero(tmp_path, capsys):
    path = tmp_path / "stiff_hang.toml"
    path.write_text(STIFF.replace("[solver]", '[task]\nkind = "hang"\ngrasp = 0\n[solver]'))
    code = cli.main(["search", str(path), "--vary", "speed=0.4,0.5", "--device", "cpu", "--no-progress",
                     "--duration", "0.1", "--out", str(tmp_path / "b.usd")])
    assert code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("warp-cloth: error: every candidate failed (8)")  # 4 corners x 2
    assert not (tmp_path / "b.usd").exists()
    code = cli.main(_argv(DATASET + ["--dt", "0.5", "--grasp", "0,9"], tmp_path))
    assert code == 1
    assert _one_error_line(capsys).startswith("warp-cloth: error: every state failed (2")


def test_warnings_are_one_line(capsys):
    import warnings

    warnings.simplefilter("always")
    cli._warning(UserWarning("strain 2.5 beyond\ntau 0.1"), UserWarning, "x.py", 1)
    assert capsys.readouterr().err == "warp-cloth: warning: strain 2.5 beyond tau 0.1\n"
