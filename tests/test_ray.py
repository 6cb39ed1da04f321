"""The Ray executor on a local cluster: the same batches give the same results as in process."""

import dataclasses
import functools
import json

import numpy as np
import pytest
import ray
from executor_comparisons import fits_in_process_and_through, read_database, same_databases

import warp_cloth as wc
from warp_cloth import dataset, executors

TOWEL = wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)
HANG = functools.partial(wc.tasks.Hang, height=0.3)  # library callables only: Ray workers must import them
GRASPS = ["bottom_left", "bottom_right", "top_left", "top_right", 3, 17]


@pytest.fixture(scope="module")
def cluster():
    # A cluster of its own ("local"), never one another process on this machine started.
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="ERROR")
    yield executors.RayExecutor(retries=1)
    ray.shutdown()


def rows_of(result):
    return [(row["index"], row["rank"], row["score"], row["failed"]) for row in result.table]


def test_a_search_on_ray_ranks_exactly_as_in_process(cluster):
    candidates = [{"cloth": TOWEL, "grasp": g} for g in GRASPS]
    options = {"metric": "hang_height", "device": "cpu", "batch_size": 2, "dt": 1e-3, "duration": 0.3}
    here = wc.search(HANG, candidates, **options)
    there = wc.search(HANG, candidates, executor=cluster, **options)
    assert cluster.device == "cpu"
    assert rows_of(there) == rows_of(here)
    assert all(not row["failed"] for row in there.table)


def test_a_batch_that_raises_on_a_worker_is_reported_and_the_others_finish(cluster):
    outcomes = sorted(cluster.map(int, [["not a number"], "7"]), key=lambda outcome: outcome.index)
    assert outcomes[0].value is None and "TypeError" in outcomes[0].error and "after 2 tries" in outcomes[0].error
    assert outcomes[1].value == 7 and outcomes[1].error is None


def test_a_candidate_whose_world_is_refused_fails_alone_on_a_worker(cluster):
    brittle = wc.garments.towel(0.3, 0.2, 0.05, material=dataclasses.replace(wc.materials.SEED_TABLE_I,
                                                                            k_structural=1e6))
    # The brittle cloth makes its Simulator refuse dt = 1 ms: that candidate fails, not its batch.
    candidates = [{"cloth": TOWEL, "grasp": "bottom_left"}, {"cloth": brittle, "grasp": "bottom_left"},
                  {"cloth": TOWEL, "grasp": "top_right"}]
    for runner in (cluster, None):
        result = wc.search(HANG, candidates, metric="hang_height", device="cpu", batch_size=2, dt=1e-3,
                           duration=0.2, executor=runner)
        failed = [row for row in result.table if row["failed"]]
        assert [row["index"] for row in failed] == [1]
        assert "its batch failed" not in failed[0]["reason"] and "stable step" in failed[0]["reason"]
        assert len([row for row in result.table if not row["failed"]]) == 2


MATERIALS = {"seed": wc.materials.SEED_TABLE_I,
             "stiffer": dataclasses.replace(wc.materials.SEED_TABLE_I, k_structural=0.6)}


def test_a_dataset_on_ray_writes_the_same_files_as_in_process(cluster, tmp_path):
    options = {"grasps": [0, 6, 28, 34], "materials": MATERIALS, "height": 0.3, "dt": 1e-3, "duration": 0.3,
               "batch_size": 2, "device": "cpu"}
    dataset.generate(TOWEL, tmp_path / "here", **options)
    dataset.generate(TOWEL, tmp_path / "there", executor=cluster, **options)
    same_databases(read_database(tmp_path / "here"), read_database(tmp_path / "there"))
    assert len(read_database(tmp_path / "here")) == 8


class StopAfter(executors.InProcessExecutor):
    """Runs ``count`` batches, then stops as a killed job would."""

    def __init__(self, count):
        self.count = count

    def map(self, function, batches):
        for k, outcome in enumerate(super().map(function, batches)):
            if k == self.count:
                raise KeyboardInterrupt
            yield outcome


def test_a_stopped_dataset_job_resumes_to_the_same_files(tmp_path):
    options = {"grasps": [0, 6, 28, 34], "materials": MATERIALS, "height": 0.3, "dt": 1e-3, "duration": 0.3,
               "batch_size": 2, "device": "cpu"}
    with pytest.raises(KeyboardInterrupt):
        dataset.generate(TOWEL, tmp_path / "stopped", executor=StopAfter(2), **options)
    assert len(read_database(tmp_path / "stopped")) == 4  # two whole batches were on disk
    dataset.generate(TOWEL, tmp_path / "stopped", **options)
    dataset.generate(TOWEL, tmp_path / "whole", **options)
    same_databases(read_database(tmp_path / "stopped"), read_database(tmp_path / "whole"))


def test_material_fitting_on_ray_matches_in_process(cluster):
    here, there = fits_in_process_and_through(cluster, duration=2.0, points=5)
    assert sorted(here.trials) == sorted(there.trials)
    assert here.scale == there.scale



# The command line on the same local cluster: `--ray local` joins the Ray this process already started.
def cli_json(tmp_path, name, *extra):
    from warp_cloth import cli

    out = tmp_path / f"{name}.json"
    code = cli.main(["search", "hang", "--grasp", "grid:3", "--duration", "0.3", "--batch-size", "4", "--device", "cpu",
                     "--no-progress", "--out", str(tmp_path / f"{name}.usd"), "--json", str(out), *extra])
    assert code == 0
    return json.loads(out.read_text())["rows"]


def test_the_command_line_search_of_a_scene_file_runs_on_ray_as_in_process(cluster, tmp_path):
    # The hang scene's task factory crosses to the workers (it pickles: the file's tables, not built objects).
    there = cli_json(tmp_path, "there", "--ray", "local")
    here = cli_json(tmp_path, "here")
    assert len(here) == 8 and not any(row["failed"] for row in here)  # grid:3 of the 10 x 5 cloth: 4 x 2 points
    assert there == here  # the same candidates, ranks and scores to the bit (JSON floats round-trip)


def test_the_command_line_dataset_runs_on_ray_as_in_process(cluster, tmp_path):
    from warp_cloth import cli

    for name, extra in (("here", []), ("there", ["--ray", "local"])):
        assert cli.main(["dataset", "towel", "--grasp", "all-corners", "--height", "0.3", "--duration", "0.3",
                         "--dt", "1e-3", "--batch-size", "2", "--device", "cpu", "--no-progress",
                         "--out", str(tmp_path / name), *extra]) == 0
    here = read_database(tmp_path / "here")
    assert len(here) == 4
    same_databases(here, read_database(tmp_path / "there"))


def test_a_scene_file_task_factory_pickles_and_builds_the_same_task():
    import pickle

    from warp_cloth.scenefile import load_scene_file

    for name in ("hang", "spread", "fold"):
        scene_file = load_scene_file(name)
        factory = pickle.loads(pickle.dumps(scene_file.task_factory()))
        task = factory()
        assert type(task) is type(scene_file.task) and task is not scene_file.task
        assert np.array_equal(task.start_positions, scene_file.task.start_positions)
        assert task.duration == scene_file.task.duration
        assert factory(speed=0.25).duration > task.duration  # the override reaches the task


def test_a_ray_client_address_without_ray_client_says_what_to_install(monkeypatch, capsys):
    import sys

    from warp_cloth import cli

    monkeypatch.setitem(sys.modules, "grpc", None)  # as where ray[client] (grpcio) is not installed
    with pytest.raises(wc.ConfigurationError, match=r"pip install 'warp-cloth\[ray\]'"):
        executors.RayExecutor("ray://head:10001")
    with pytest.raises(wc.ConfigurationError, match="Ray Client"):
        wc.search(HANG, [{"cloth": TOWEL, "grasp": 0}], metric="hang_height", executor="ray://head:10001")
    assert cli.main(["search", "hang", "--ray", "ray://head:10001", "--no-progress"]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "--ray ray://head:10001 connects through Ray Client" in error
    assert "pip install 'warp-cloth[ray]'" in error


def test_an_address_with_no_cluster_behind_it_says_what_to_do(monkeypatch, capsys):
    from warp_cloth import cli

    def no_cluster(**options):  # what ray.init(address="auto") raises when nothing runs
        raise ConnectionError("Could not find any running Ray instance. Please specify the one to connect to by "
                              "setting `--address` flag or `RAY_ADDRESS` environment variable.")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", no_cluster)
    with pytest.raises(wc.ConfigurationError, match="ray start --head"):
        executors.RayExecutor("auto")
    assert cli.main(["search", "hang", "--ray", "auto", "--no-progress"]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "--ray auto found no Ray cluster to join" in error
    assert "--address" not in error and "--ray local" in error
