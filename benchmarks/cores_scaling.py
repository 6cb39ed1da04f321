"""One grasp search on this machine's CPU cores: in process against 1, 2, ... worker processes.

Warp's CPU backend runs a launch on one thread, so a batched run of many worlds uses one core;
``executor="processes:N"`` (warp_cloth.process_pool) runs the batches in N worker processes. The
search hangs a towel (``--size`` particles a side at 2 cm) by ``--candidates`` grasp points (each
particle in turn), one batch of all candidates, as ``wc.search`` is usually called. On N workers the
driver splits that batch into N near-equal parts; the fair baseline for those numbers is the same
parts run one after another in this process (``in process, N parts``), and the script checks that
the rankings are equal to the bit. Also printed: the one-batch in-process time (what a user without
workers gets), the pool's start (process spawn, imports, Warp's start; kernels loaded from the cache by
the first batch are in the untimed warm-up run), the spread over ``--repeat`` runs, the speed-ups, and
the load average before and after (the machine is quiet when it stays well under the core count).

    python benchmarks/cores_scaling.py                                  # 64 candidates, 1 and 2 workers
    python benchmarks/cores_scaling.py --candidates 256 --workers 1 2 4 8 16 --repeat 5
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import time
from pathlib import Path

from common import describe_machine, emit, write_results

import warp_cloth as wc
from warp_cloth.process_pool import ProcessPool, split_for_workers, usable_cores


def towel_task(size: int, spacing: float):
    cloth = wc.Cloth.grid(nx=size, ny=size, spacing=spacing, material=wc.materials.SEED_TABLE_I, plane="xy",
                          name="towel")
    return cloth, functools.partial(wc.tasks.Hang, cloth, height=0.5)


def timed_search(task, candidates, batch_size, executor, options, repeats):
    """Wall times [s] of ``repeats`` searches after one warm-up, and the last ranking."""
    times, ranking = [], None
    for k in range(repeats + 1):
        start = time.perf_counter()
        result = wc.search(task, candidates, batch_size=batch_size, executor=executor, **options)
        if k:
            times.append(time.perf_counter() - start)
        ranking = [(row["index"], row["score"], row["failed"]) for row in result.table]
    return times, ranking


def resident_mib(pid: int) -> float:
    """A process's resident memory [MiB] (Linux /proc), 0 where it cannot be read."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def cpu_seconds(pid: int) -> float:
    """CPU time [s] a process has used (user + system, Linux /proc), 0 where it cannot be read."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


def summary(times) -> dict:
    return {"median_s": round(statistics.median(times), 3), "min_s": round(min(times), 3),
            "max_s": round(max(times), 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--candidates", type=int, default=64, help="grasp candidates (worlds) in the search")
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2], help="worker process counts to try")
    parser.add_argument("--size", type=int, default=20, help="particles along each side of the towel")
    parser.add_argument("--spacing", type=float, default=0.02, help="lattice spacing [m]")
    parser.add_argument("--duration", type=float, default=0.25, help="simulated time of each hang [s]")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs of each configuration (after a warm-up)")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args()

    cloth, task = towel_task(args.size, args.spacing)
    candidates = [{"grasp": k % cloth.particle_count} for k in range(args.candidates)]
    options = {"metric": "hang_height", "device": "cpu", "dt": 1e-3, "duration": args.duration}
    steps = round(args.duration / 1e-3)
    work = args.candidates * cloth.particle_count * steps  # particle-steps per search
    load_before = os.getloadavg()
    print(f"{args.candidates} candidates, towel {args.size} x {args.size} ({cloth.particle_count} particles), "
          f"{steps} steps; usable cores {usable_cores()}; load average before {load_before[0]:.2f}")

    one_batch, _ = timed_search(task, candidates, args.candidates, None, options, args.repeat)
    rows = [{"run": "in process, 1 batch", "workers": 0, "parts": 1, **summary(one_batch)}]
    for workers in args.workers:
        parts = split_for_workers([list(range(args.candidates))], workers)
        part_size = max(len(part) for part in parts)  # the same composition in process: batches of that size
        here, here_ranking = timed_search(task, candidates, part_size, None, options, args.repeat)
        pool = ProcessPool(workers)
        start = time.perf_counter()
        pool.start()
        start_s = time.perf_counter() - start
        with pool:
            pids = pool.start()
            cpu_before, wall_before = sum(cpu_seconds(pid) for pid in pids), time.perf_counter()
            there, there_ranking = timed_search(task, candidates, args.candidates, pool, options, args.repeat)
            worker_mib = max(resident_mib(pid) for pid in pids)
            # The cores the workers had: their CPU time over the wall time of the runs (warm-up included)
            cores_used = (sum(cpu_seconds(pid) for pid in pids) - cpu_before) / (time.perf_counter() - wall_before)
        if there_ranking != here_ranking:
            raise SystemExit(f"{workers} workers ranked differently from the same batches in process")
        rows.append({"run": f"in process, {len(parts)} parts", "workers": 0, "parts": len(parts), **summary(here)})
        rows.append({"run": f"{workers} workers", "workers": workers, "parts": len(parts), **summary(there),
                     "pool_start_s": round(start_s, 2), "worker_rss_mib": round(worker_mib),
                     "cores_used": round(cores_used, 2),
                     "speedup_vs_same_parts": round(statistics.median(here) / statistics.median(there), 2),
                     "speedup_vs_one_batch": round(statistics.median(one_batch) / statistics.median(there), 2),
                     "bitwise_equal": True})
    load_after = os.getloadavg()
    print(f"this process (in-process runs): {resident_mib(os.getpid()):.0f} MiB resident")
    print(f"{'run':22s} {'median s':>9s} {'min':>7s} {'max':>7s} {'M p-steps/s':>12s} {'x same parts':>13s} "
          f"{'x 1 batch':>10s} {'pool start s':>13s} {'worker MiB':>11s} {'cores used':>11s}")
    for row in rows:
        rate = work / row["median_s"] / 1e6
        print(f"{row['run']:22s} {row['median_s']:9.3f} {row['min_s']:7.3f} {row['max_s']:7.3f} {rate:12.2f} "
              f"{row.get('speedup_vs_same_parts', ''):>13} {row.get('speedup_vs_one_batch', ''):>10} "
              f"{row.get('pool_start_s', ''):>13} {row.get('worker_rss_mib', ''):>11} "
              f"{row.get('cores_used', ''):>11}")
        if row["workers"]:
            emit(f"cores_scaling.{row['workers']}", "speedup_vs_same_parts", row["speedup_vs_same_parts"])
    quiet = max(load_before[0], load_after[0]) < 0.5 * usable_cores()
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} (1 min) on {usable_cores()} cores: "
          f"{'quiet' if quiet else 'loaded'} (the average counts this benchmark too: 1 runnable process in "
          "process, N during N workers; 'cores used' near N says the workers had their cores); rankings bitwise "
          "equal to the same batches in process")
    meta = {**describe_machine("cpu"), "usable_cores": usable_cores(), "load_before": load_before,
            "load_after": load_after, "candidates": args.candidates, "particles": cloth.particle_count,
            "steps": steps, "repeat": args.repeat}
    write_results(args.out, "cores_scaling_cpu", rows, meta)


if __name__ == "__main__":
    main()
