"""What runs print besides their results: Warp's log lines only when asked (--verbose, wc.set_verbose), one
compile notice on a cold kernel cache, no CUDA warning on a machine without CUDA, progress for long calls."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth import _output, _progress
from warp_cloth.experiments import two_corner_scene

ROOT = Path(__file__).resolve().parent.parent
HAS_CUDA = wp.get_cuda_device_count() > 0
BANNER = f"Warp {wp.config.version} initialized"
MODULE_LINE = "Module warp_cloth.kernels.integrate"
NOTICE = "warp-cloth: compiling Warp kernels"


def _environment(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in (_output.VERBOSE_VARIABLE, _output.WORKER_VARIABLE)}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


def _python(code: str, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          cwd=ROOT, env=_environment(**env), timeout=300)


def _cli(*args, cwd=None, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "warp_cloth.cli", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, env=_environment(**env), timeout=300)


def test_the_command_line_hides_warps_log_lines_unless_verbose(tmp_path):
    quiet = _cli("run", "pinned", "--duration", "0.05", "--out", str(tmp_path / "a.usd"), "--no-progress")
    assert quiet.returncode == 0, quiet.stderr
    for text in (quiet.stdout, quiet.stderr):
        assert BANNER not in text and "Module " not in text and "CUDA warning" not in text, text
    assert "scene pinned" in quiet.stdout
    loud = _cli("--verbose", "run", "pinned", "--duration", "0.05", "--out", str(tmp_path / "b.usd"), "--no-progress")
    assert loud.returncode == 0, loud.stderr
    assert BANNER in loud.stdout and MODULE_LINE in loud.stdout, loud.stdout
    from warp_cloth.cli import _parser

    assert _parser().parse_args(["search", "--verbose"]).verbose  # after the command too
    assert not _parser().parse_args(["run"]).verbose


RUN = """
    import warp_cloth as wc
    {before}
    sim = wc.Simulator(wc.experiments.two_corner_scene(wc.materials.SEED_TABLE_I), dt=1e-3, device="cpu")
    sim.run(0.05)
    print("ran")
"""


def test_the_api_hides_warps_log_lines_unless_set_verbose():
    quiet = _python(RUN.format(before=""))
    assert quiet.returncode == 0 and "ran" in quiet.stdout, quiet.stderr
    assert BANNER not in quiet.stdout + quiet.stderr and "Module " not in quiet.stdout + quiet.stderr
    assert quiet.stderr == "", quiet.stderr  # on a machine without CUDA: no driver warning either
    loud = _python(RUN.format(before="wc.set_verbose(True)"))
    assert BANNER in loud.stdout and MODULE_LINE in loud.stdout, loud.stdout
    environment = _python(RUN.format(before=""), WARP_CLOTH_VERBOSE="1")
    assert BANNER in environment.stdout and MODULE_LINE in environment.stdout, environment.stdout


def test_a_log_level_the_user_chose_before_importing_is_kept():
    chosen = _python("""
        import warp as wp
        wp.config.log_level = wp.LOG_ERROR
        import warp_cloth as wc
        assert wp.config.log_level == wp.LOG_ERROR, wp.config.log_level
        wc.set_verbose(True)
        assert wp.config.log_level == wp.LOG_INFO
        wc.set_verbose(False)
        assert wp.config.log_level == wp.LOG_WARNING
        print("kept")
    """)
    assert "kept" in chosen.stdout, chosen.stderr
    started = _python("""
        import warp as wp
        wp.init()
        import warp_cloth
    """)
    assert BANNER in started.stdout  # Warp started by the user: its banner is the user's, not held back


def test_set_verbose_refuses_a_non_boolean():
    with pytest.raises(wc.ConfigurationError, match="verbose"):
        wc.set_verbose("yes")


COLD = """
    import warp as wp
    from warp_cloth import _output
    from warp_cloth.kernels import forces
    print("first", _output.compile_notice([forces], "cpu"))
    print("again", _output.compile_notice([forces], "cpu"))
    {then}
"""


def test_the_compile_notice_shows_once_on_a_cold_cache_and_not_on_a_warm_one(tmp_path):
    # One small module compiled (no precompiled header: one module builds faster without).
    compile_forces = 'wp.config.use_precompiled_headers = False; wp.load_module(forces, device="cpu")'
    cold = _python(COLD.format(then=compile_forces), WARP_CACHE_PATH=str(tmp_path))
    assert "first True" in cold.stdout and "again False" in cold.stdout, cold.stdout + cold.stderr
    lines = [line for line in cold.stderr.splitlines() if line.startswith(NOTICE)]
    assert len(lines) == 1, cold.stderr
    assert "roughly 5 s" in lines[0] and "once" in lines[0] and str(tmp_path) in lines[0]
    warm = _python(COLD.format(then=""), WARP_CACHE_PATH=str(tmp_path))  # forces is compiled there now
    assert "first False" in warm.stdout and NOTICE not in warm.stderr, warm.stdout + warm.stderr


def test_no_compile_notice_in_a_ray_worker_of_ours(monkeypatch, capfd):
    from warp_cloth.kernels import forces

    monkeypatch.setitem(_output._state, "noticed", False)
    monkeypatch.setattr(_output, "_missing_from_cache", lambda modules, device: list(modules))
    monkeypatch.setenv(_output.WORKER_VARIABLE, "1")
    assert not _output.compile_notice([forces], "cpu")
    monkeypatch.delenv(_output.WORKER_VARIABLE)
    assert _output.compile_notice([forces], "cpu")
    assert capfd.readouterr().err.count(NOTICE) == 1
    assert _output.worker_environment()[_output.WORKER_VARIABLE] == "1"


def test_the_command_line_says_it_compiles_before_it_does(tmp_path):
    """A cold cache: the notice is the first line, before the (long) compile; the process is stopped there."""
    process = subprocess.Popen([sys.executable, "-m", "warp_cloth.cli", "run", "pinned", "--out",
                                str(tmp_path / "p.usd")], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                               text=True, cwd=ROOT, env=_environment(WARP_CACHE_PATH=str(tmp_path / "cache")))
    try:
        first = process.stderr.readline()
    finally:
        process.kill()
        process.wait()
    assert first.startswith(NOTICE) and "3 modules" in first, first
    assert not (tmp_path / "p.usd").exists()


def test_simulators_and_tasks_ask_for_the_notice_before_loading_their_kernels(monkeypatch):
    from warp_cloth import simulator, tasks
    from warp_cloth.kernels import diagnostics, integrate, kinematics

    asked = []
    monkeypatch.setattr(simulator, "compile_notice", lambda modules, device: asked.append(("sim", set(modules))))
    monkeypatch.setattr(tasks, "compile_notice", lambda modules, device: asked.append(("task", set(modules))))
    towel = wc.garments.towel(0.2, 0.1, 0.05, material=wc.materials.SEED_TABLE_I)
    wc.tasks.Hang(towel, height=0.1).run(dt=1e-3, device="cpu", duration=0.02)
    assert asked[0][0] == "task" and kinematics in asked[0][1]
    assert asked[1][0] == "sim" and {integrate, diagnostics} <= asked[1][1]


def test_cuda_asked_for_gives_one_clean_message_where_there_is_none(tmp_path, capfd):
    from warp_cloth.cli import main

    capfd.readouterr()
    status = main(["run", "pinned", "--device", "cuda", "--duration", "0.05", "--out", str(tmp_path / "p.usd")])
    cli = capfd.readouterr()
    try:
        wc.Simulator(two_corner_scene(wc.materials.SEED_TABLE_I), device="cuda")
        refused = None
    except wc.ConfigurationError as error:
        refused = str(error)
    api = capfd.readouterr()
    if HAS_CUDA:  # a GPU machine: CUDA asked for is CUDA given
        assert status == 0 and refused is None, cli.err
        return
    lines = cli.err.splitlines()
    assert status == 1 and len(lines) == 1, cli.err
    assert lines[0].startswith("warp-cloth: error: --device cuda: this machine has no CUDA device") and \
        "--device cpu" in lines[0], lines[0]
    assert refused.startswith('device="cuda": this machine has no CUDA device'), refused
    assert api.err == "" and api.out == "", api  # nothing of Warp's own CUDA errors


def test_fit_material_shows_one_bar_over_every_scale(capsys):
    base = wc.materials.SEED_TABLE_I
    sim = wc.Simulator(two_corner_scene(base), dt=1e-3, device="cpu")
    sim.run(0.1)
    observed = sim.positions()
    capsys.readouterr()
    wc.vision.fit_material(two_corner_scene, base, observed, duration=0.1, device="cpu", rounds=2, points=3,
                           progress=True)
    err = capsys.readouterr().err
    assert "fitting: 100%" in err and "7/7 scale" in err, err  # 2 rounds of 3 scales and the check of the answer
    wc.vision.fit_material(two_corner_scene, base, observed, duration=0.1, device="cpu", rounds=1, points=3)
    assert "fitting" not in capsys.readouterr().err


def test_a_batch_run_in_process_moves_its_bar_frame_by_frame():
    bar = _progress.job_bar(4, "searching", "candidate")
    seen = []

    def work(batch):
        sim = wc.Simulator([two_corner_scene(wc.materials.SEED_TABLE_I)] * len(batch), dt=1e-3, device="cpu")
        sim.run(0.2, fps=20)  # 4 frames
        seen.append(bar.bar.n)
        return batch

    try:
        bar.call(work, ["a", "b"])
        assert seen[-1] == pytest.approx(2 * 0.95)  # its frames moved it; the batch's end counts the rest
        bar.done(2)
        assert bar.bar.n == pytest.approx(2)
    finally:
        bar.close()
    assert _progress.frame_ticker(10) is None  # outside a batch, a run moves no bar


def test_ray_tasks_carry_the_callers_verbosity_and_mark_their_workers(monkeypatch):
    """The tasks' runtime environment (a worker started with WARP_CLOTH_VERBOSE follows it at import: the API
    test above); a real local cluster showed the same (worker log level WARNING, then INFO after set_verbose)."""
    from warp_cloth.executors import RayExecutor

    given = []

    class FakeRay:
        def remote(self, function):
            return self

        def options(self, **options):
            given.append(options["runtime_env"]["env_vars"])
            return self

    executor = RayExecutor.__new__(RayExecutor)
    executor.ray, executor.retries, executor.num_gpus = FakeRay(), 0, 0.0
    monkeypatch.setitem(_output._state, "verbose", False)
    next(executor.map(len, []), None)
    monkeypatch.setitem(_output._state, "verbose", True)
    next(executor.map(len, []), None)
    assert given == [{"WARP_CLOTH_VERBOSE": "0", "WARP_CLOTH_RAY_WORKER": "1"},
                     {"WARP_CLOTH_VERBOSE": "1", "WARP_CLOTH_RAY_WORKER": "1"}]


def test_lookup_shows_a_bar_over_the_states_it_reads(tmp_path, capsys):
    towel = wc.garments.towel(0.2, 0.1, 0.05, material=wc.materials.SEED_TABLE_I)
    entries = wc.dataset.generate(towel, tmp_path / "db", grasps=[0, 4], materials={"seed": wc.materials.SEED_TABLE_I},
                                  height=0.2, dt=1e-3, duration=0.1, device="cpu")
    import numpy as np

    with np.load(tmp_path / "db" / entries[1]["file"]) as stored:
        depth = stored["depth"]
    capsys.readouterr()
    found = wc.dataset.lookup(tmp_path / "db", depth=depth, k=1, progress=True)
    assert found[0]["grasp"] == entries[1]["grasp"]
    err = capsys.readouterr().err
    assert "looking up: 100%" in err and "2/2 state" in err, err


def test_the_cli_notice_counts_the_arm_kernels_for_a_task_scene(tmp_path):
    from warp_cloth._output import _scene_has_task

    assert _scene_has_task(None) and _scene_has_task("hang")  # the main job lifts the cloth with a UR5
    assert not _scene_has_task("pinned")
    mine = tmp_path / "mine.toml"
    mine.write_text('[cloth]\nkind = "grid"\n[task]\nkind = "hang"\n')
    assert _scene_has_task(str(mine)) and not _scene_has_task(str(tmp_path / "missing.toml"))


def test_a_gradients_first_call_says_which_tape_modules_must_compile(monkeypatch, capfd):
    # Every module taken as missing from the cache: the notice names the tape's kernels, as the Simulator's does.
    monkeypatch.setitem(_output._state, "noticed", False)
    asked = []
    monkeypatch.setattr(_output, "_missing_from_cache", lambda modules, device: asked.extend(modules) or list(modules))
    monkeypatch.setattr(_output, "_cached", set())
    cloth = wc.Cloth.grid(nx=3, ny=2, spacing=0.05, plane="xz", origin=(0.0, 0.0, 0.5))
    scene = wc.Scene(cloth).pin([0, 2])
    wc.diff.value_and_grad(scene, wc.diff.PositionLoss(cloth.positions), "density", duration=0.004, dt=2e-3,
                           device="cpu")
    names = {m.__name__.rsplit(".", 1)[-1] for m in asked}
    assert {"diff_step", "diff_loss", "diff_fused", "diff_reverse"} <= names
    assert capfd.readouterr().err.count(NOTICE) == 1
