"""No data lost or mixed: dataset entries keyed by content, hostile indexes refused, broken candidates fail alone."""

import dataclasses
import functools
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth import dataset
from warp_cloth.errors import ConfigurationError
from warp_cloth.executors import run_separable

SEED = wc.materials.SEED_TABLE_I
TOWEL = wc.garments.towel(0.2, 0.1, 0.05, material=SEED)
CAMERA = wc.vision.Camera.looking_at(eye=(0.1, -2.0, 1.2), target=(0.1, 0.0, 1.0), width=32, height=24)
OPTIONS = {"materials": {"seed": SEED}, "camera": CAMERA, "height": 0.3, "dt": 1e-3, "duration": 0.05,
           "device": "cpu"}
HANG = functools.partial(wc.tasks.Hang, height=0.3)


def _states(directory):
    """key -> (file, grasp, points) for every entry, checking each file holds what its index entry says."""
    out = {}
    for entry in json.loads((directory / dataset.INDEX_NAME).read_text())["entries"]:
        with np.load(directory / entry["file"]) as data:
            assert str(data["key"]) == entry["key"] and str(data["grasp"]) == str(entry["grasp"])
            out[entry["key"]] = (entry["file"], entry["grasp"], data["points"].copy())
    return out


def test_a_resume_with_a_changed_grasp_list_only_adds_or_skips(tmp_path):
    db = tmp_path / "db"
    dataset.generate(TOWEL, db, grasps=[0, 3], **OPTIONS)
    before = _states(db)
    stamps = {f: os.stat(db / f).st_mtime_ns for f, _, _ in before.values()}
    entries = dataset.generate(TOWEL, db, grasps=[6, 3, 0, 6], **OPTIONS)  # reordered, one new, one twice
    after = _states(db)
    assert sorted(e["grasp"] for e in entries) == [0, 3, 6]
    for key, (name, grasp, points) in before.items():  # kept: same name, same state, never rewritten
        assert after[key][0] == name and after[key][1] == grasp and np.array_equal(after[key][2], points)
        assert os.stat(db / name).st_mtime_ns == stamps[name]
    assert all(name.startswith(f"seed-{grasp}-") for name, grasp, _ in after.values())
    # Every state is the one its grasp gives when generated from scratch in another order.
    fresh = _states(_generate(tmp_path / "fresh", [6, 0, 3]))
    assert fresh.keys() == after.keys()
    for key in fresh:
        assert fresh[key][:2] == after[key][:2] and np.array_equal(fresh[key][2], after[key][2])


def test_a_resume_removes_the_temporary_files_a_killed_run_left(tmp_path):
    db = _generate(tmp_path / "db", [0])
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    stale = db / f".seed-99-0123456789ab.npz.{process.pid}.0123abcd.tmp.npz"
    stale.write_bytes(b"half a state")
    _generate(db, [0])  # nothing to simulate, and that file is never written again
    assert not stale.exists()


def _generate(directory, grasps, **changes):
    dataset.generate(TOWEL, directory, grasps=grasps, **{**OPTIONS, **changes})
    return directory


def test_a_changed_task_option_adds_entries_under_other_names(tmp_path):
    db = _generate(tmp_path / "db", [0])
    _generate(db, [0], height=0.25)
    states = _states(db)
    assert len(states) == 2 and len({name for name, _, _ in states.values()}) == 2


def test_a_changed_material_under_an_existing_name_is_refused(tmp_path):
    db = _generate(tmp_path / "db", [0])
    index = (db / dataset.INDEX_NAME).read_text()
    denser = dataclasses.replace(SEED, density=2 * SEED.density)
    with pytest.raises(ConfigurationError, match=r"'seed' differs.*density"):
        _generate(db, [0, 3], materials={"seed": denser})
    assert (db / dataset.INDEX_NAME).read_text() == index
    _generate(db, [0], materials={"seed_denser": denser})  # under its own name it is added
    assert {e["material"] for e in json.loads((db / dataset.INDEX_NAME).read_text())["entries"]} == {
        "seed", "seed_denser"}


def test_another_camera_for_an_existing_database_is_refused(tmp_path):
    db = _generate(tmp_path / "db", [0])
    other = wc.vision.Camera.looking_at(eye=(0.1, -2.5, 1.2), target=(0.1, 0.0, 1.0), width=32, height=24)
    with pytest.raises(ConfigurationError, match="camera"):
        _generate(db, [3], camera=other)


@pytest.mark.parametrize("hostile", ["parent", "absolute", "symlink"])
def test_lookup_refuses_an_index_that_leads_out_of_its_folder(tmp_path, hostile):
    db = _generate(tmp_path / "db", [0])
    index = json.loads((db / dataset.INDEX_NAME).read_text())
    entry = index["entries"][0]
    outside = tmp_path / "outside.npz"
    outside.write_bytes((db / entry["file"]).read_bytes())  # a readable file: only the path is wrong
    if hostile == "parent":
        entry["file"] = "../outside.npz"
    elif hostile == "absolute":
        entry["file"] = str(outside)
    else:
        (db / "link.npz").symlink_to(outside)
        entry["file"] = "link.npz"
    (db / dataset.INDEX_NAME).write_text(json.dumps(index))
    with np.load(outside) as data:
        depth = data["depth"]
    with pytest.raises(ConfigurationError, match="refusing to read"):
        dataset.lookup(db, depth=depth)


def test_lookup_reads_a_symlink_that_stays_inside_its_folder(tmp_path):
    db = _generate(tmp_path / "db", [0])
    index = json.loads((db / dataset.INDEX_NAME).read_text())
    entry = index["entries"][0]
    (db / "alias.npz").symlink_to(db / entry["file"])
    entry["file"] = "alias.npz"
    (db / dataset.INDEX_NAME).write_text(json.dumps(index))
    with np.load(db / "alias.npz") as data:
        assert dataset.lookup(db, depth=data["depth"])[0]["distance"] == 0.0


def test_a_dataset_grasp_that_cannot_be_built_fails_alone(device, tmp_path):
    entries = dataset.generate(TOWEL, tmp_path / "db", grasps=[0, 10**6, 3], **{**OPTIONS, "device": device})
    assert sorted(e["grasp"] for e in entries) == [0, 3]
    failed = json.loads((tmp_path / "db" / dataset.INDEX_NAME).read_text())["failed"]
    assert [f["grasp"] for f in failed] == [10**6] and "1000000" in failed[0]["reason"]


def test_a_search_with_broken_candidates_ranks_the_others_and_reports_each_broken_one(device):
    brittle = wc.garments.towel(0.2, 0.1, 0.05, material=dataclasses.replace(SEED, k_structural=1e6))
    good = [{"cloth": TOWEL, "grasp": g} for g in (0, 3, 14)]
    broken = {1: ({"cloth": TOWEL, "grasp": "nowhere"}, "no point named 'nowhere'"),  # ConfigurationError
              3: ({"cloth": TOWEL, "grasp": 0, "height": 5.0}, "UnreachableTarget"),
              4: ({"cloth": TOWEL, "grasp": 10**6}, "1000000"),  # a raw error of the factory
              5: ({"cloth": brittle, "grasp": 0}, "stable step")}  # its world alone is refused
    candidates = [good[0], broken[1][0], good[1], broken[3][0], broken[4][0], broken[5][0], good[2]]
    options = {"metric": "hang_height", "device": device, "dt": 1e-3, "duration": 0.05}
    result = wc.search(HANG, candidates, **options)  # the default batch size: one chunk for all
    failed = {row["index"]: row["reason"] for row in result.table if row["failed"]}
    assert failed.keys() == broken.keys()
    for index, (_, reason) in broken.items():
        assert reason in failed[index] and "its batch failed" not in failed[index]
    ranked = [row for row in result.table if not row["failed"]]
    assert sorted(row["index"] for row in ranked) == [0, 2, 6] and [row["rank"] for row in ranked] == [1, 2, 3]
    alone = wc.search(HANG, good, **options)  # the good ones score to the bit as without the broken ones
    assert sorted(row["score"] for row in ranked) == sorted(row["score"] for row in alone.table)


def test_candidates_that_cannot_share_a_simulator_run_in_batches_of_their_own(device):
    thick = wc.garments.towel(0.2, 0.1, 0.05, material=dataclasses.replace(SEED, thickness=0.004))
    candidates = [{"cloth": TOWEL, "grasp": 0}, {"cloth": thick, "grasp": 0}, {"cloth": TOWEL, "grasp": 3}]
    result = wc.search(HANG, candidates, metric="hang_height", device=device, dt=1e-3, duration=0.05)
    assert not any(row["failed"] for row in result.table)


def test_run_separable_reraises_a_batch_error_no_item_explains():
    def run(items):
        raise MemoryError("the whole batch is too big")

    with pytest.raises(MemoryError):
        run_separable(run, [1, 2, 3], probe=lambda item: None)

    def probe(item):
        if item == 2:
            raise ValueError("two is bad")

    def run_without_two(items):
        if 2 in items:
            raise RuntimeError("batch")
        return sum(items)

    assert run_separable(run_without_two, [1, 2, 3], probe) == (([1, 3], 4), [(2, "ValueError: two is bad")])
