"""USD export: one Mesh per cloth with time-sampled points, topology written once.

``pxr`` (usd-core) is imported only when a file is written.
"""

from __future__ import annotations

import numpy as np

from ._atomic import atomic_path


def write_cloth_usd(path, *, name: str, faces, frames: list, fps: float, thickness: float) -> None:
    """Write frames of particle positions to ``path`` (.usd, .usda or .usdc), whole or not at all.

    Args:
        name: prim name under ``/World``.
        faces: (f, 3) or (f, 4) particle indices, or None to write a Points prim.
        frames: list of (n, 3) positions [m]; frame k is written at time code k.
        fps: frames per second; sets ``timeCodesPerSecond`` and ``framesPerSecond``.
        thickness: cloth thickness [m], used as point width when there are no faces.
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # lazy: pxr is heavy

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(len(frames) - 1)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    prim_path = Sdf.Path("/World").AppendChild(name)
    if faces is not None:
        geometry = UsdGeom.Mesh.Define(stage, prim_path)
        faces = np.asarray(faces, dtype=np.int32)
        geometry.CreateFaceVertexCountsAttr(Vt.IntArray([faces.shape[1]] * len(faces)))
        geometry.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.reshape(-1)))
        geometry.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        geometry.CreateDoubleSidedAttr(True)
    else:
        geometry = UsdGeom.Points.Define(stage, prim_path)
        count = len(frames[0])
        geometry.CreateWidthsAttr(Vt.FloatArray([thickness] * count))
    points = geometry.CreatePointsAttr()
    extent = geometry.CreateExtentAttr()
    for code, positions in enumerate(frames):
        positions = np.asarray(positions, dtype=np.float32)
        points.Set(Vt.Vec3fArray.FromNumpy(positions), code)
        low, high = positions.min(axis=0), positions.max(axis=0)
        extent.Set(Vt.Vec3fArray([Gf.Vec3f(*low.tolist()), Gf.Vec3f(*high.tolist())]), code)
    with atomic_path(path) as temporary:
        if not stage.GetRootLayer().Export(temporary):
            raise OSError(f"USD could not write {path}")
