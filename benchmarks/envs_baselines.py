"""Success rates of the scripted baselines (wc.envs.scripted) over seeded episodes, for every task and garment.

    python benchmarks/envs_baselines.py --episodes 100 --envs 20 --out benchmarks/results/envs_baselines.json
    python benchmarks/envs_baselines.py --tasks Unfold --garments shirt pants --episodes 20 --envs 10
    python benchmarks/envs_baselines.py --device cuda:0 --episodes 100 --envs 100

Each (task, garment) runs ``scripted.evaluate``: batches of ``--envs`` worlds of one Simulator (many
environments per call), batch b reset with seed ``--seed + b``, the task's scripted policy for its
default number of steps, judged at the last step. ClothFlatten runs with ``variations=1``, so each
episode starts from its own crumple (the default pool of 4 per world would repeat starts). Each row
gives the episodes, successes, the rate with its 95 % Wilson interval, the mean normalized
performance and the wall time; the JSON file is rewritten (whole) after every batch (a row
still running has ``"complete": false``), so a long run that is stopped keeps what it measured.
``--budget S`` stops starting new batches of a row after S seconds (the row then reports the
episodes it did). An episode is (batch seed, world) at a given ``--envs``, so a row splits across
processes: ``--seed 5 --episodes 50`` runs batches 5-9 of ``--seed 0 --episodes 100``, the same episodes.

``--conditions`` runs each row also with the garment's material and size at the ends of the ranges the
environments randomise (``CONDITIONS``: "light", silk at 0.8 x the size and 0.5 x the stiffness; "heavy",
denim at 1.2 x and 2 x); ``--policies default HeldCount`` runs Spread also with round 6's fixed hold
(scripted.HeldCount) on the same episodes. Each row reports its episodes' lengths (``steps_mean``,
``steps_max``): a Spread episode ends when LiftAndLay lets go, which its hold decides.

    python benchmarks/envs_baselines.py --tasks Spread --garments pants --conditions default light heavy \
        --policies default HeldCount --episodes 100 --envs 10 --out spread.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time

import warp as wp

from warp_cloth._atomic import write_text
from warp_cloth.envs import scripted
from warp_cloth.envs.tasks import TASKS

GARMENTS = {"ClothFlatten": ("towel", "shirt", "pants"), "ClothFold": ("towel", "shirt", "pants"),
            "ClothDrop": ("towel",), "Hang": ("towel", "shirt", "pants"), "Unfold": ("towel", "shirt", "pants"),
            "Spread": ("towel", "shirt", "pants")}

CONDITIONS = {"default": {},
              "light": {"material": "silk", "size_range": (0.8, 0.8), "stiffness_range": (0.5, 0.5)},
              "heavy": {"material": "denim", "size_range": (1.2, 1.2), "stiffness_range": (2.0, 2.0)}}
"""Task options per condition: the default cotton garment, and the ends of the size and stiffness ranges the tests
randomise over (size 0.8-1.2, stiffness 0.5-2) with the lightest and the heaviest material preset."""
POLICIES = {"HeldCount": scripted.HeldCount}
"""Policies other than a task's own (``--policies``): Spread's fixed hold of round 6."""


def wilson(successes: int, episodes: int, z: float = 1.96) -> tuple:
    """The 95 % Wilson score interval (low, high) of a success rate."""
    if episodes == 0:
        return 0.0, 1.0
    p = successes / episodes
    centre = (p + z * z / (2 * episodes)) / (1 + z * z / episodes)
    half = z * math.sqrt(p * (1 - p) / episodes + z * z / (4 * episodes * episodes)) / (1 + z * z / episodes)
    return max(0.0, centre - half), min(1.0, centre + half)


def measure(task: str, garment: str, episodes: int, envs: int, seed: int, device, budget: float | None,
            on_batch=None, condition: str = "default", policy: str = "default") -> dict:
    """One row; ``on_batch(row)`` is called with the row so far (``complete`` False) after every batch."""
    start = time.perf_counter()
    done, successes, performance = 0, 0, []
    batch = 0
    row, lengths = {}, []
    policy_class = scripted.POLICIES[task] if policy == "default" else POLICIES[policy]
    while done < episodes and (budget is None or batch == 0 or time.perf_counter() - start < budget):
        take = min(envs, episodes - done)
        options = {"variations": 1} if task == "ClothFlatten" else {}  # every episode its own crumple
        result = scripted.evaluate(task, take, num_envs=take, seed=seed + batch, device=device, garment=garment,
                                   policy=policy_class, **options, **CONDITIONS[condition])
        lengths.extend(result["steps"])
        successes += result["successes"]
        performance.append(result["normalized_performance"] * take)
        done += take
        batch += 1
        low, high = wilson(successes, done)
        row = {"task": task, "garment": garment, "policy": policy_class.__name__, "condition": condition,
               "options": CONDITIONS[condition], "episodes": done,
               "asked": episodes, "successes": successes, "success_rate": successes / done, "wilson95": [low, high],
               "normalized_performance": sum(performance) / done, "wall_s": time.perf_counter() - start,
               "batch_envs": envs, "steps_max": max(lengths), "steps_mean": sum(lengths) / len(lengths),
               "complete": False}
        if on_batch is not None and done < episodes:
            on_batch(row)
    row["complete"] = True
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="+", default=list(GARMENTS), choices=list(TASKS))
    parser.add_argument("--garments", nargs="+", default=["towel", "shirt", "pants"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--envs", type=int, default=20, help="worlds per batch (environments per call)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--budget", type=float, default=None, help="seconds per row before no new batch starts")
    parser.add_argument("--out", default=None, help="JSON file, rewritten after each batch")
    parser.add_argument("--conditions", nargs="+", default=["default"], choices=list(CONDITIONS))
    parser.add_argument("--policies", nargs="+", default=["default"], choices=["default", *POLICIES],
                        help="HeldCount: Spread's fixed hold, on Spread rows only")
    args = parser.parse_args()
    rows = []
    header = {"warp": wp.config.version, "device": args.device, "machine": platform.machine(),
              "load_average_start": os.getloadavg(), "episodes": args.episodes, "envs": args.envs, "seed": args.seed}
    print(f"{'task':<13}{'garment':<8}{'condition':<10}{'policy':<13}{'successes':>12}{'rate':>7}{'wilson 95%':>15}"
          f"{'norm.':>7}{'steps':>7}{'wall s':>8}", flush=True)
    for task in args.tasks:
        for garment in GARMENTS[task]:
            if garment not in args.garments:
                continue
            for condition in args.conditions:
                for policy in args.policies:
                    if policy != "default" and task != "Spread":
                        continue
                    rows.append(run_row(args, header, rows, task, garment, condition, policy))


def run_row(args, header, rows, task, garment, condition, policy) -> dict:
    def save(partial, done_rows=tuple(rows)):
        if args.out:
            write_text(args.out, json.dumps({**header, "load_average_now": os.getloadavg(),
                                             "rows": [*done_rows, partial]}, indent=1) + "\n")

    row = measure(task, garment, args.episodes, args.envs, args.seed, args.device, args.budget, save, condition,
                  policy)
    low, high = row["wilson95"]
    print(f"{task:<13}{garment:<8}{condition:<10}{row['policy']:<13}{row['successes']:>6}/{row['episodes']:<5}"
          f"{row['success_rate']:>7.2f}   [{low:.2f}, {high:.2f}]{row['normalized_performance']:>7.2f}"
          f"{row['steps_mean']:>7.1f}{row['wall_s']:>8.0f}", flush=True)
    save(row)
    return row

if __name__ == "__main__":
    main()
