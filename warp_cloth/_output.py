"""What a run prints besides its results: Warp's own log lines only when asked, one line when kernels compile,
no CUDA warning on a machine without CUDA unless CUDA was asked for.

The rule for Warp's settings (``warp.config``), applied once when warp_cloth is imported:

- Warp's log level is lowered from Warp's default (``wp.LOG_INFO``) to ``wp.LOG_WARNING``, so Warp's
  banner ("Warp 1.20.1 initialized ...") and its "Module ... load on device ..." lines stay out of the
  output; Warp's warnings and errors still show. A level you set before importing warp_cloth (anything
  but Warp's default) is kept as it is, and so is everything else in ``warp.config``.
- If Warp is not started yet, warp_cloth starts it (``wp.init()``, about 0.1 s) and holds back what the
  start prints: the banner, and on a machine without an NVIDIA driver Warp's "Could not find or load the
  NVIDIA CUDA driver" warning (printed by Warp's native library on every start). Anything else it prints
  goes to stderr as usual. Asking for CUDA there (``device="cuda"``) raises a ConfigurationError that says
  so. If you started Warp yourself before importing warp_cloth, nothing is held back.
- ``set_verbose(True)`` (the CLI's ``--verbose``; ``WARP_CLOTH_VERBOSE=1`` in the environment at import)
  turns Warp's info lines back on (``wp.LOG_INFO``), prints what the start held back, and sets
  ``WARP_CLOTH_VERBOSE`` so subprocesses and Ray workers (whose tasks carry it) follow.
  ``set_verbose(False)`` lowers the level to ``wp.LOG_WARNING`` again.

The compile notice: before a Simulator (or a task's inverse kinematics) loads its kernel modules, those
not yet in Warp's kernel cache for the device (``warp.config.kernel_cache_dir``, ``WARP_CACHE_PATH``) are
counted; if any is missing, one line goes to stderr saying that kernels are compiling, roughly how long
it takes, and that it happens once. At most once per process, never in a Ray worker of ours
(``WARP_CLOTH_RAY_WORKER``), and never when Warp's kernel cache is off.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile

from .errors import ConfigurationError

__all__ = ["add_cli_flags", "check_device", "cli_start", "compile_notice", "is_verbose", "set_verbose", "start_warp",
           "worker_environment"]

VERBOSE_VARIABLE = "WARP_CLOTH_VERBOSE"
WORKER_VARIABLE = "WARP_CLOTH_RAY_WORKER"
# Seconds one kernel module takes to compile, roughly (CPU: clang on one core; CUDA: NVRTC).
SECONDS_PER_MODULE = {"cpu": 4.0, "cuda": 3.0}
_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"

_cached: set = set()  # (module name, device alias) found compiled in the kernel cache
_state = {"verbose": False, "held_out": "", "held_err": "", "no_driver": False, "noticed": False}


def _truthy(text) -> bool:
    return str(text).strip().lower() in ("1", "true", "yes", "on")


def _warp_started() -> bool:
    context = sys.modules.get("warp._src.context") or sys.modules.get("warp.context")
    return getattr(context, "runtime", None) is not None


def start_warp() -> None:
    """Start Warp under the rule above (called once, by ``import warp_cloth``)."""
    import warp as wp

    if _truthy(os.environ.get(VERBOSE_VARIABLE, "")):
        _state["verbose"] = True
        wp.init()
        return
    warp_default = wp.config.log_level == wp.LOG_INFO
    if _warp_started():
        if warp_default:
            wp.config.log_level = wp.LOG_WARNING
        return
    out, err = _init_holding_output(wp)
    if warp_default:
        wp.config.log_level = wp.LOG_WARNING
    kept = []
    for line in err.splitlines(keepends=True):
        if _DRIVER_WARNING in line:
            _state["no_driver"] = True
            _state["held_err"] += line
        else:
            kept.append(line)
    _state["held_out"] = out
    if kept:
        sys.stderr.write("".join(kept))


def _init_holding_output(wp) -> tuple:
    """``wp.init()`` with its stdout (Python's) and stderr (the file descriptor: Warp's native library writes
    there) captured; returns both texts. Without a usable descriptor 2, Warp starts as usual."""
    out = io.StringIO()
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        with contextlib.redirect_stdout(out):
            wp.init()
        return out.getvalue(), ""
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), 2)
        try:
            with contextlib.redirect_stdout(out):
                wp.init()
            sys.stderr.flush()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        capture.seek(0)
        err = capture.read().decode("utf-8", errors="replace")
    return out.getvalue(), err


def set_verbose(verbose: bool = True) -> None:
    """Show Warp's own log lines (banner, module loads; ``wp.LOG_INFO``) or hide them again (``wp.LOG_WARNING``).

    The first ``set_verbose(True)`` also prints what Warp said when it started (held back on import).
    Subprocesses and warp-cloth's Ray tasks follow (through ``WARP_CLOTH_VERBOSE``).
    """
    import warp as wp

    from ._validate import check_bool

    verbose = check_bool("verbose", verbose)
    _state["verbose"] = verbose
    os.environ[VERBOSE_VARIABLE] = "1" if verbose else "0"
    if not verbose:
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
        return
    wp.config.log_level = min(wp.config.log_level, wp.LOG_INFO)
    held_out, held_err = _state["held_out"], _state["held_err"]
    _state["held_out"] = _state["held_err"] = ""
    if held_out:
        sys.stdout.write(held_out)
        sys.stdout.flush()
    if held_err:
        sys.stderr.write(held_err)


def is_verbose() -> bool:
    """Whether Warp's own log lines are on (``set_verbose``)."""
    return _state["verbose"]


def worker_environment() -> dict:
    """The environment variables a Ray task of ours carries: the caller's verbosity, and that it is a worker."""
    return {VERBOSE_VARIABLE: "1" if _state["verbose"] else "0", WORKER_VARIABLE: "1"}


def check_device(device, name: str = "device"):
    """``wp.get_device(device)``, or a ConfigurationError naming ``name`` (as the user wrote it).

    CUDA asked for on a machine without it fails here in one clean message, before Warp's native library
    prints its own CUDA errors.
    """
    import warp as wp

    if isinstance(device, str) and device.strip().lower().startswith("cuda") and wp.get_cuda_device_count() == 0:
        why = "no NVIDIA CUDA driver was found" if _state["no_driver"] else "Warp sees no CUDA device"
        raise ConfigurationError(
            f'{name}="{device}": this machine has no CUDA device ({why}); use {name}="cpu" (the default '
            "where there is no CUDA)")
    try:
        return wp.get_device(device)
    except Exception as error:  # Warp raises plain RuntimeError/ValueError for unknown devices
        raise ConfigurationError(f"{name} {device!r} is not available: {error}") from None


def _missing_from_cache(modules, device) -> list:
    """The Python modules among ``modules`` whose Warp kernels are not compiled in the kernel cache for ``device``."""
    import warp as wp

    context = sys.modules.get("warp._src.context") or sys.modules.get("warp.context")
    resolve = getattr(context, "_resolve_launch_block_dim", None)  # the block size a launch compiles for
    missing = []
    for module in modules:
        warp_module = wp.get_module(module.__name__)
        default = None if device.is_cpu else warp_module.options["block_dim"]
        block_dim = resolve(device, default) if resolve is not None else (1 if device.is_cpu else default)
        folder = os.path.join(wp.config.kernel_cache_dir, warp_module.get_module_identifier(block_dim))
        binary = warp_module._get_compile_output_name(device, block_dim=block_dim)
        if not os.path.exists(os.path.join(folder, binary)):
            missing.append(module)
    return missing


def compile_notice(modules, device=None) -> bool:
    """Print the compile notice if any of ``modules`` (Python modules holding Warp kernels) must compile for
    ``device`` (a Warp device or its name; None: Warp's default). Returns whether it printed."""
    if _state["noticed"] or _truthy(os.environ.get(WORKER_VARIABLE, "")):
        return False
    import warp as wp

    if not wp.config.cache_kernels:
        return False
    try:
        device = wp.get_device(device)
        unknown = [m for m in modules if (m.__name__, device.alias) not in _cached]
        if not unknown:  # found in the cache before: a task built per candidate checks once
            return False
        missing = _missing_from_cache(unknown, device)
    except Exception:  # a Warp whose cache layout we do not know: say nothing rather than something wrong
        return False
    _cached.update((m.__name__, device.alias) for m in unknown if m not in missing)
    if not missing:
        return False
    _state["noticed"] = True
    kind = "cuda" if device.is_cuda else "cpu"
    seconds = max(5, 5 * round(SECONDS_PER_MODULE[kind] * len(missing) / 5))
    print(f"warp-cloth: compiling Warp kernels for {device} ({len(missing)} module{'s' * (len(missing) > 1)}, "
          f"roughly {seconds} s, longer on a busy machine); this happens once: they are cached in "
          f"{wp.config.kernel_cache_dir}", file=sys.stderr, flush=True)
    return True


def add_cli_flags(parser, command_parsers: dict) -> None:
    """``--verbose`` on the command line: before the command (``warp-cloth --verbose run``) or after it."""
    import argparse

    text = "show Warp's own log lines (its banner, each kernel module's load and compile time)"
    parser.add_argument("--verbose", action="store_true", help=text)
    for command in command_parsers.values():
        if command is not parser:
            command.add_argument("--verbose", action="store_true", default=argparse.SUPPRESS, help=text)


def cli_start(args) -> None:
    """What the command line does before a command that simulates: Warp's log lines on with ``--verbose``,
    ``--device`` checked (one clean error for CUDA on a machine without it), the compile notice for the
    kernels every run loads."""
    if getattr(args, "verbose", False):
        set_verbose(True)
    if args.command in ("run", "search", "dataset"):
        from .kernels import colliders, diagnostics, integrate, kinematics, strain_limit

        device = check_device(getattr(args, "device", None), "device")
        modules = (integrate, strain_limit, diagnostics)
        if args.command != "run" or _scene_has_task(getattr(args, "scene", None)):  # arms (IK) and a table
            modules += (kinematics, colliders)
        compile_notice(modules, device)


def _scene_has_task(scene) -> bool:
    """Whether the run's scene (a built-in name or a TOML path) has a [task]: arms and a table to compile.
    A scene that cannot be read says so later, in the run's own error."""
    from pathlib import Path

    from .scenefile import builtin_scene_files, tomllib

    path = builtin_scene_files().get(scene or "hang", scene)
    try:
        return "task" in tomllib.loads(Path(path).read_text())
    except (OSError, TypeError, ValueError):
        return False
