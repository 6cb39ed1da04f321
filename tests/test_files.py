"""Files are written whole or not at all: no temporary left on failure, stale ones cleaned, modes and links kept."""

import contextlib
import errno
import os
import resource
import signal
import subprocess
import sys

import numpy as np
import pytest

from warp_cloth._atomic import atomic_path, stale_temporaries, write_text
from warp_cloth.usd import write_cloth_usd
from warp_cloth.vision.images import write_png


def _leftovers(directory):
    return sorted(name for name in os.listdir(directory) if ".tmp" in name)


@contextlib.contextmanager
def _disk_full_after(size):
    """Writes past ``size`` bytes fail with EFBIG, as on a full disk (RLIMIT_FSIZE; SIGXFSZ ignored)."""
    old_limit = resource.getrlimit(resource.RLIMIT_FSIZE)
    old_handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (size, old_limit[1]))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, old_limit)
        signal.signal(signal.SIGXFSZ, old_handler)


def _dead_pid():
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_an_exception_mid_write_leaves_no_temporary_and_the_old_file_intact(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="boom"), atomic_path(target) as temporary:
        with open(temporary, "w") as stream:
            stream.write("half of the new")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("writer", ["text", "png", "usd"])
def test_a_full_disk_half_way_leaves_no_temporary_and_the_error_names_the_target(tmp_path, writer):
    target = tmp_path / {"text": "out.txt", "png": "out.png", "usd": "out.usda"}[writer]
    target.write_bytes(b"old")
    frames = [np.random.default_rng(k).random((400, 3)) for k in range(20)]
    write = {"text": lambda: write_text(target, "x" * 100_000),
             "png": lambda: write_png(target, np.random.default_rng(0).random((200, 200))),
             "usd": lambda: write_cloth_usd(target, name="cloth", faces=None, frames=frames, fps=30.0,
                                            thickness=0.01)}[writer]
    with _disk_full_after(4096), pytest.raises(OSError) as caught:
        write()
    assert str(target) in str(caught.value)
    assert ".tmp" not in str(caught.value)
    assert target.read_bytes() == b"old"
    assert _leftovers(tmp_path) == []


def test_an_oserror_names_the_target_and_keeps_its_class_and_errno(tmp_path):
    target = tmp_path / "out.bin"
    with pytest.raises(OSError) as caught, atomic_path(target) as temporary:
        raise OSError(errno.ENOSPC, "No space left on device", temporary)
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(target)
    assert ".tmp" not in str(caught.value)


def test_a_stale_temporary_of_a_killed_run_is_removed_by_the_next_write_and_a_live_ones_is_kept(tmp_path):
    target = tmp_path / "index.json"
    dead = tmp_path / f".index.json.{_dead_pid()}.0123abcd.tmp.json"
    live = tmp_path / f".index.json.{os.getppid()}.0123abcd.tmp.json"  # a writer still running
    other = tmp_path / f".other.json.{_dead_pid()}.0123abcd.tmp.json"  # another target's
    for path in (dead, live, other):
        path.write_text("partial")
    assert stale_temporaries(target) == [dead]
    write_text(target, "new")
    assert target.read_text() == "new"
    assert not dead.exists() and live.exists() and other.exists()


def test_the_temporary_is_named_after_the_target_and_this_process(tmp_path):
    with atomic_path(tmp_path / "scene.usda") as temporary:
        name = os.path.basename(temporary)
        open(temporary, "w").close()
    assert name.startswith(f".scene.usda.{os.getpid()}.") and name.endswith(".tmp.usda")


def test_an_overwrite_keeps_the_permissions_and_a_new_file_gets_the_usual_mode(tmp_path):
    target = tmp_path / "secret.json"
    target.write_text("old")
    os.chmod(target, 0o600)
    write_text(target, "new")
    assert target.read_text() == "new" and (os.stat(target).st_mode & 0o777) == 0o600
    umask = os.umask(0o022)
    try:
        write_text(tmp_path / "fresh.json", "x")
    finally:
        os.umask(umask)
    assert (os.stat(tmp_path / "fresh.json").st_mode & 0o777) == 0o644


def test_a_symlinked_target_is_written_through_and_stays_a_link(tmp_path):
    (tmp_path / "real").mkdir()
    real = tmp_path / "real" / "data.json"
    real.write_text("old")
    os.chmod(real, 0o640)
    link = tmp_path / "data.json"
    link.symlink_to(real)
    write_text(link, "new")
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text() == "new" and (os.stat(real).st_mode & 0o777) == 0o640
    assert _leftovers(tmp_path) == [] and _leftovers(tmp_path / "real") == []


def test_a_missing_directory_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing"):
        write_text(tmp_path / "missing" / "out.json", "x")
