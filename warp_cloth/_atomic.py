"""Write files whole or not at all: write a temporary file beside the target, then rename it over the target.

Every file warp-cloth writes (USD, PNG, meshes, the dataset's index and states, benchmark results,
the command line's JSON) goes through ``atomic_path``:

- the temporary file is ``.<target name>.<pid>.<random>.tmp<suffix>`` in the target's directory
  (the suffix kept, so writers that pick a format from it still do); it is removed on every
  failure path, and a stale one left by a killed run (its process is gone) is removed by the next
  write to the same target;
- an overwrite keeps the target's permission bits (a 0600 file stays 0600); a new file gets the
  usual mode (0666 less the umask);
- a target that is a symbolic link is written through: the file it points at is replaced (the
  temporary file lies beside that file) and the link stays a link;
- errors name the target path, never the temporary file.
"""

import contextlib
import errno
import os
import re
import secrets
import stat
from pathlib import Path

__all__ = ["atomic_path", "resolve_target", "stale_temporaries", "stale_temporaries_in", "write_bytes", "write_text"]

_TEMPORARY = re.compile(r"\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp")
_ANY_TEMPORARY = re.compile(r"\..+\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp(\.[^.]*)?")


def resolve_target(path) -> Path:
    """The file a write to ``path`` replaces: ``path`` itself, or the file its symbolic link(s) lead to."""
    target = Path(path)
    if target.is_symlink():
        return Path(os.path.realpath(target))
    return target


def _temporary_name(target: Path) -> str:
    return f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp{target.suffix}"


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    except (OSError, OverflowError):
        return False
    return True


def stale_temporaries(path) -> list:
    """Temporary files of earlier writes to ``path`` whose process is gone (a killed run left them)."""
    target = resolve_target(path)
    return [p for p in stale_temporaries_in(target.parent) if p.name.startswith(f".{target.name}.")
            and _TEMPORARY.fullmatch(p.name[len(target.name) + 1:len(p.name) - len(target.suffix)])]


def stale_temporaries_in(directory) -> list:
    """Every temporary file in ``directory`` (of any target) whose process is gone."""
    stale = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(directory):
            match = _ANY_TEMPORARY.fullmatch(entry.name)
            if match and entry.is_file(follow_symlinks=False) and not _alive(int(match["pid"])):
                stale.append(Path(directory) / entry.name)
    return sorted(stale)


def _named(error: BaseException, temporary: str, target: Path) -> BaseException:
    """``error`` as it would read had it been raised for ``target`` (an OSError keeps its class and errno)."""
    if isinstance(error, OSError) and error.errno is not None:
        return type(error)(error.errno, error.strerror, str(target))
    if isinstance(error, OSError):
        text = str(error).replace(temporary, str(target))
        return type(error)(text if str(target) in text else f"cannot write {target}: {text}")
    text = str(error)
    if temporary in text or Path(temporary).name in text:
        text = text.replace(temporary, str(target)).replace(Path(temporary).name, target.name)
        try:
            return type(error)(text)
        except Exception:  # an exception class with another constructor
            return OSError(errno.EIO, f"cannot write {target}: {type(error).__name__}: {text}")
    return error


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path with the target's suffix; on success it replaces ``path`` atomically.

    On any error (in the writer or in the rename) the temporary file is removed, an existing file
    at ``path`` stays untouched, and the error names ``path``. See the module docstring for
    permissions, symbolic links and stale temporary files.
    """
    given, target = Path(path), resolve_target(path)
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir():
        raise FileNotFoundError(f"cannot write {path}: directory {directory} does not exist")
    if target.is_dir():
        raise IsADirectoryError(f"cannot write {path}: it is a directory")
    try:
        mode = stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    for stale in stale_temporaries(target):
        with contextlib.suppress(OSError):
            os.unlink(stale)
    temporary = str(directory / _temporary_name(target))
    try:
        descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as error:
        raise _named(error, temporary, given) from None
    try:
        os.fchmod(descriptor, mode)
    finally:
        os.close(descriptor)
    try:
        yield temporary
        with open(temporary, "rb") as stream:  # on disk before the rename: whole or not at all
            os.fsync(stream.fileno())
        os.chmod(temporary, mode)  # a writer may have re-created the file with its own mode
        os.replace(temporary, target)
    except BaseException as error:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        if isinstance(error, Exception):
            named = _named(error, temporary, given)
            if named is not error:
                raise named from None
        raise


def write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path``, whole or not at all (see ``atomic_path``)."""
    with atomic_path(path) as temporary, open(temporary, "wb") as stream:
        stream.write(data)


def write_text(path, text: str) -> None:
    """Write ``text`` to ``path``, whole or not at all (see ``atomic_path``)."""
    with atomic_path(path) as temporary, open(temporary, "w") as stream:
        stream.write(text)
