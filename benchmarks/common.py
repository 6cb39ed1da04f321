"""Shared helpers for the benchmark scripts: machine description, timing, result files."""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time

import warp as wp

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # run from a checkout too


def describe_machine(device) -> dict:
    device = wp.get_device(device)
    info = {
        "python": platform.python_version(),
        "warp": wp.config.version,
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "device": str(device),
        "device_name": device.name,
    }
    if device.is_cuda:
        info["gpu_memory_gib"] = round(device.total_memory / 2**30, 1)
    return info


def median_time(function, repeats: int, device) -> float:
    """Median wall time [s] of ``function()`` over ``repeats`` runs, each ended by a device sync."""
    times = []
    for _ in range(repeats):
        wp.synchronize_device(device)
        start = time.perf_counter()
        function()
        wp.synchronize_device(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def replayed_time(run, repeats: int, device) -> float:
    """Median seconds of ``run()`` after one warm-up call; on CUDA ``run`` is captured once and replayed as a graph."""
    run()
    if wp.get_device(device).is_cuda:
        with wp.ScopedCapture(device=device) as recorded:
            run()
        return median_time(lambda: wp.capture_launch(recorded.graph), repeats, device)
    return median_time(run, repeats, device)


def copy_bandwidth(device, megabytes: int = 512, repeats: int = 20) -> float:
    """Device-to-device copy bandwidth [bytes/s], counting bytes read plus bytes written."""
    count = megabytes * 2**20 // 4
    source = wp.zeros(count, dtype=float, device=device)
    target = wp.empty(count, dtype=float, device=device)
    wp.copy(target, source)
    seconds = median_time(lambda: wp.copy(target, source), repeats, device)
    return 2.0 * count * 4 / seconds


def write_results(directory: str, stem: str, rows: list, meta: dict) -> None:
    """Write rows (list of dicts) as CSV and, with meta, as JSON; each file whole or not at all."""
    from warp_cloth._atomic import write_text

    os.makedirs(directory, exist_ok=True)
    keys = list(dict.fromkeys(k for row in rows for k in row))  # every row's keys; a missing one is blank
    lines = [",".join(keys)] + [",".join(str(row.get(k, "")) for k in keys) for row in rows]
    write_text(os.path.join(directory, f"{stem}.csv"), "\n".join(lines) + "\n")
    write_text(os.path.join(directory, f"{stem}.json"), json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")


def emit(name: str, metric: str, value) -> None:
    """Print one flat ``name.metric value`` line."""
    print(f"{name}.{metric} {value}", flush=True)
