"""A database of simulated cloth states: grasps x materials of a garment, each hung by a UR5, seen by a camera.

``generate`` runs every (grasp, material) as a world of batched Hang tasks and writes, for each,
``<index>.npz`` (final points and faces, depth image, silhouette, grasp, material) plus
``index.json``. ``lookup`` finds the entries nearest to a new depth image or silhouette, which
recovers the grasp that produced an observation (the paper's proposed use of such a database).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

import numpy as np

from ._atomic import atomic_path, write_text
from .errors import ConfigurationError
from .executors import BatchDriver
from .vision import Camera, dissimilarity, render_depth

__all__ = ["INDEX_NAME", "default_camera", "generate", "load_camera", "lookup"]

INDEX_NAME = "index.json"


def default_camera(cloth_width: float, table_height: float = 0.7, height: float = 1.0) -> Camera:
    """A Kinect-like 320 x 240 camera 2 m in front of where a Hang task lifts the cloth, looking at it."""
    return Camera.looking_at(eye=(0.5 * cloth_width, -2.0, table_height + 0.5 * height + 0.2),
                             target=(0.5 * cloth_width, 0.0, table_height + 0.5 * height), width=320, height=240)


def generate(cloth, out_dir, *, grasps, materials: dict, camera: Camera | None = None, height: float = 0.6,
             duration: float | None = None, dt=None, batch_size: int = 256, device=None, progress: bool = False,
             executor=None, **task_options) -> list:
    """Simulate every grasp with every material (Hang tasks, batched) and write the database to ``out_dir``.

    Args:
        cloth: the garment (a towel, shirt, pants...), laid flat on the table by each task.
        grasps: grasp points (indices or the cloth's point names).
        materials: name -> Material.
        camera: the camera whose depth image and silhouette are stored; default ``default_camera``.
        height: lift height [m]; duration: simulated time [s] (default the task's).
        executor: None (this process), "ray", a Ray address or a ``warp_cloth.executors`` executor;
            each batch is then a Ray task, and its files are written here as it arrives.
    Returns the index entries. Each batch's files are written whole or not at all as soon as it
    finishes, and the index after it; a stopped run resumes, keeping the entries already on disk
    (same grasp and material). Grasps that cannot be built (out of the arm's reach), batches that
    fail and worlds that diverge are listed under "failed" in the index.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not materials:
        raise ConfigurationError("generate needs at least one material")
    driver = BatchDriver(executor, device)
    camera = camera or default_camera(float(np.ptp(cloth.positions[:, 0])), height=height)
    jobs = [(g, name) for name in materials for g in grasps]
    entries = _read_index(out)
    done = {(e["grasp"], e["material"]) for e in entries}
    todo = [(k, g, name) for k, (g, name) in enumerate(jobs) if (_key(g), name) not in done]
    failed = []
    # One material per batch: worlds of a batch share the thickness, and may not share anything else.
    batches = driver.chunk(todo, batch_size, key=lambda job: job[2])
    work = functools.partial(_simulate_batch, cloth=cloth, materials=materials, camera=camera, height=height,
                             duration=duration, dt=dt, device=driver.device, task_options=task_options)
    for _, results in driver.run(work, batches, failed=lambda job, reason: (*job, reason),
                                 progress=("dataset", "state") if progress else None, done=len(jobs) - len(todo)):
        for k, g, name, result in results:
            if isinstance(result, str):
                failed.append({"grasp": _key(g), "material": name, "reason": result})
                continue
            points, depth = result
            entry = {"file": f"{k:06d}.npz", "grasp": _key(g), "material": name,
                     "parameters": dataclasses.asdict(materials[name])}
            with atomic_path(out / entry["file"]) as temporary, open(temporary, "wb") as handle:
                np.savez_compressed(handle, points=points, faces=cloth.faces, depth=depth, silhouette=depth > 0,
                                    grasp=np.asarray(str(entry["grasp"])), material=np.asarray(name))
            entries.append(entry)
        entries.sort(key=lambda e: e["file"])
        _write_index(out, entries, camera, failed)
    if not batches:  # nothing left to simulate: still leave an index (each batch above wrote one)
        _write_index(out, entries, camera, failed)
    return entries


def _simulate_batch(batch, *, cloth, materials, camera, height, duration, dt, device, task_options) -> list:
    """One batch of (index, grasp, material name): each world's (points, depth) or the reason it failed."""
    from .tasks import Hang, run_batch

    results, built = [], []
    for k, g, name in batch:
        try:
            built.append(((k, g, name), Hang(_with_material(cloth, materials[name]), grasp=g, height=height,
                                               **task_options)))
        except ValueError as error:  # an unreachable grasp (KinematicsError) or a bad point name
            results.append((k, g, name, f"{type(error).__name__}: {error}"))
    if not built:
        return results
    sim, _, _ = run_batch([t for _, t in built], dt=dt, duration=duration, device=device)
    for world, ((k, g, name), _) in enumerate(built):
        if world in sim.failed:
            results.append((k, g, name, sim.failed[world]))
            continue
        points = sim.positions(world)
        results.append((k, g, name, (points, render_depth((points, cloth.faces), camera, device=device))))
    return results


def _with_material(cloth, material):
    """The same garment with another material (masses follow the density)."""
    from .cloth import Cloth

    return Cloth(cloth.rest_positions, springs=cloth.springs, material=material, areas=cloth.areas, faces=cloth.faces,
                 name=cloth.name, lattice=cloth.lattice, points=cloth.points)


def _key(grasp):
    return int(grasp) if isinstance(grasp, (int, np.integer)) else str(grasp)


def _read_index(out: Path) -> list:
    path = out / INDEX_NAME
    if not path.is_file():
        return []
    return [e for e in json.loads(path.read_text())["entries"] if (out / e["file"]).is_file()]


def _write_index(out: Path, entries: list, camera: Camera, failed: list) -> None:
    cam = {"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy, "k1": camera.k1, "k2": camera.k2,
           "width": camera.width, "height": camera.height, "pose": camera.pose.tolist()}
    write_text(out / INDEX_NAME, json.dumps({"camera": cam, "entries": entries, "failed": failed}, indent=1) + "\n")


def load_camera(out_dir) -> Camera:
    """The camera a database was rendered with."""
    data = json.loads((Path(out_dir) / INDEX_NAME).read_text())["camera"]
    return Camera(data["fx"], data["fy"], data["cx"], data["cy"], np.asarray(data["pose"]), data["width"],
                  data["height"], k1=data["k1"], k2=data["k2"])


def lookup(out_dir, *, depth=None, silhouette=None, k: int = 1) -> list:
    """The ``k`` database entries nearest to an observation, best first, each with its ``distance``.

    With a silhouette the distance is the dissimilarity [%]; with a depth image it is the mean
    absolute depth difference [m] over pixels either image sees (a missing return counts as 0 m).
    """
    out = Path(out_dir)
    entries = _read_index(out)
    if not entries:
        raise ConfigurationError(f"no database in {out} (no {INDEX_NAME} with entries)")
    if (depth is None) == (silhouette is None):
        raise ConfigurationError("lookup takes one observation: depth= or silhouette=")
    observed = np.asarray(depth if depth is not None else silhouette)
    scored = []
    for entry in entries:
        with np.load(out / entry["file"]) as data:
            stored = data["depth"] if depth is not None else data["silhouette"]
        if stored.shape != observed.shape:
            raise ConfigurationError(f"the observation is {observed.shape}, the database's images {stored.shape}")
        if depth is not None:
            seen = (stored > 0) | (observed > 0)
            distance = float(np.abs(stored - observed)[seen].mean()) if seen.any() else 0.0
        else:
            distance = dissimilarity(stored, observed)
        scored.append({**entry, "distance": distance})
    return sorted(scored, key=lambda e: e["distance"])[:k]
