"""USD export: the scene as a viewer shows it.

The cloth is one Mesh (named after the cloth) with time-sampled points, its topology written once;
each arm's links are capsules, each collider a Sphere, Cube, Capsule or Mesh, their transforms
time-sampled where they move; the ground plane (a task's table top) is a quad under ``/World/ground``.
Every geometric prim has its extent and a display colour (the preview's, ``vision.shading.COLORS``).
``pxr`` (usd-core) is imported only when a file is written.
"""

from __future__ import annotations

import numpy as np

from ._atomic import atomic_path
from .colliders import ROBOT_LINK_RADIUS, link_segments
from .poses import segment_frame

__all__ = ["link_transforms", "write_cloth_usd"]


def _prim_name(name: str) -> str:
    """A valid USD prim name from an arm's name ("RV-M1" -> "RV_M1")."""
    cleaned = "".join(c if c.isalnum() else "_" for c in name)
    return cleaned if cleaned and not cleaned[0].isdigit() else f"arm_{cleaned}"


def link_transforms(frames: list) -> tuple[list, np.ndarray]:
    """Capsule placements for a chain's links, from its joint frames over time.

    ``frames``: per video frame, the chain's joint frames (list of 4x4, base first). Returns the
    link lengths [m] (one per pair of consecutive joint origins more than 1 mm apart) and their
    transforms, shape (video frames, links, 4, 4): a z-axis capsule centred on the origin, moved
    to lie between the two joint origins.
    """
    first = [np.asarray(f)[:3, 3] for f in frames[0]]
    pairs = link_segments(first)
    lengths = [float(np.linalg.norm(first[b] - first[a])) for a, b in pairs]
    transforms = np.zeros((len(frames), len(pairs), 4, 4))
    for t, joints in enumerate(frames):
        for link, (a, b) in enumerate(pairs):
            transforms[t, link] = segment_frame(np.asarray(joints[a])[:3, 3], np.asarray(joints[b])[:3, 3])
    return lengths, transforms


def write_cloth_usd(path, *, name: str, faces, frames: list, fps: float, thickness: float, robots=None,
                    colliders=None, ground: float | None = None) -> None:
    """Write frames of particle positions to ``path`` (.usd, .usda or .usdc), whole or not at all.

    Args:
        name: the cloth's name; its prim is ``/World/<name>`` (made a valid prim name: "my cloth" ->
            "my_cloth"; suffixed with "_" should it meet an arm's, "colliders" or "ground").
        faces: (f, 3) or (f, 4) particle indices, or None to write a Points prim.
        frames: list of (n, 3) positions [m]; frame k is written at time code k.
        fps: frames per second; sets ``timeCodesPerSecond`` and ``framesPerSecond``.
        thickness: cloth thickness [m], used as point width when there are no faces.
        robots: optional {arm name: per-frame joint frames (see ``link_transforms``)}; each arm is
            written as capsules (radius 4 cm) under ``/World/<arm>`` with time-sampled transforms.
        colliders: optional list of (collider, per-frame 4x4 poses); each becomes a Sphere, Cube,
            Capsule or Mesh prim under ``/World/colliders``, its transform time-sampled if it moves.
        ground: the height [m] of the ground plane (z up), or None for none; it is written as a
            square Mesh under ``/World/ground`` reaching well beyond everything else.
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
    taken = {"colliders", "ground", *(_prim_name(arm) for arm in (robots or {}))}
    cloth_name = _prim_name(name)
    while cloth_name in taken:
        cloth_name += "_"
    prim_path = Sdf.Path("/World").AppendChild(cloth_name)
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
    _color(geometry, "cloth")
    points = geometry.CreatePointsAttr()
    extent = geometry.CreateExtentAttr()
    for code, positions in enumerate(frames):
        positions = np.asarray(positions, dtype=np.float32)
        points.Set(Vt.Vec3fArray.FromNumpy(positions), code)
        low, high = positions.min(axis=0), positions.max(axis=0)
        extent.Set(Vt.Vec3fArray([Gf.Vec3f(*low.tolist()), Gf.Vec3f(*high.tolist())]), code)
    for arm_name, arm_frames in (robots or {}).items():
        lengths, transforms = link_transforms(arm_frames)
        arm_path = Sdf.Path("/World").AppendChild(_prim_name(arm_name))
        UsdGeom.Xform.Define(stage, arm_path)
        for link, length in enumerate(lengths):
            capsule = UsdGeom.Capsule.Define(stage, arm_path.AppendChild(f"link{link}"))
            capsule.CreateAxisAttr(UsdGeom.Tokens.z)
            capsule.CreateHeightAttr(length)
            capsule.CreateRadiusAttr(ROBOT_LINK_RADIUS)
            capsule.CreateExtentAttr(_box_extent([ROBOT_LINK_RADIUS, ROBOT_LINK_RADIUS,
                                                  0.5 * length + ROBOT_LINK_RADIUS]))
            _color(capsule, "arm")
            op = capsule.AddTransformOp()
            for code in range(len(transforms)):
                op.Set(Gf.Matrix4d(transforms[code, link].T.tolist()), code)
    if colliders:
        _write_colliders(stage, colliders)
    if ground is not None:
        _write_ground(stage, float(ground), frames, robots, colliders)
    with atomic_path(path) as temporary:
        try:
            written = stage.GetRootLayer().Export(temporary)
        except Exception as error:  # pxr.Tf.ErrorException: a write that failed half-way (a full disk)
            raise OSError(f"USD could not write {path}: {_usd_reason(error)}") from None
        if not written:
            raise OSError(f"USD could not write {path}")


def _usd_reason(error) -> str:
    """The first reason in a USD error (its text repeats one line per failed buffer flush)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[0].rsplit(" : ", 1)[-1].strip("'") if lines else type(error).__name__


def _box_extent(half) -> list:
    """The extent (low, high corners) of a box of half sizes ``half`` centred on the origin."""
    from pxr import Gf

    half = [float(h) for h in half]
    return [Gf.Vec3f(*[-h for h in half]), Gf.Vec3f(*half)]


def _color(prim, kind: str) -> None:
    """Give a geometric prim the preview's display colour for ``kind`` (cloth, arm, table, collider, ground)."""
    from pxr import Gf, Vt

    from .vision.shading import COLORS

    rgb = COLORS[kind][0] if kind == "ground" else COLORS[kind]
    prim.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*rgb)]))


def _write_ground(stage, height: float, frames: list, robots, colliders) -> None:
    """The ground plane z = ``height`` as a double-sided square Mesh, reaching 1 m (or the scene's size) past
    the cloth's, the arms' and the colliders' footprint."""
    from pxr import Gf, UsdGeom, Vt

    points = [np.asarray(f, dtype=np.float64).reshape(-1, 3) for f in frames]
    for arm_frames in (robots or {}).values():
        points.append(np.array([[np.asarray(f)[:3, 3] for f in joints] for joints in arm_frames]).reshape(-1, 3))
    for _, poses in colliders or ():
        points.append(np.array([np.asarray(p)[:3, 3] for p in poses]).reshape(-1, 3))
    everything = np.concatenate(points)
    low, high = everything[:, :2].min(axis=0), everything[:, :2].max(axis=0)
    center, half = 0.5 * (low + high), 0.5 * float(np.max(high - low)) + max(1.0, float(np.max(high - low)))
    corners = np.array([[center[0] + sx * half, center[1] + sy * half, height]
                        for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))], dtype=np.float32)
    plane = UsdGeom.Mesh.Define(stage, "/World/ground")
    plane.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(corners))
    plane.CreateFaceVertexCountsAttr(Vt.IntArray([4]))
    plane.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3]))
    plane.CreateNormalsAttr(Vt.Vec3fArray([Gf.Vec3f(0.0, 0.0, 1.0)] * 4))
    plane.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    plane.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    plane.CreateDoubleSidedAttr(True)
    plane.CreateExtentAttr([Gf.Vec3f(*corners.min(axis=0).tolist()), Gf.Vec3f(*corners.max(axis=0).tolist())])
    _color(plane, "ground")


def _write_colliders(stage, colliders) -> None:
    from pxr import Gf, Sdf, UsdGeom, Vt

    from .vision.shading import collider_color

    root = Sdf.Path("/World/colliders")
    UsdGeom.Scope.Define(stage, root)
    used = set()
    for collider, poses in colliders:
        name = _prim_name(collider.name)
        while name in used:
            name += "_"
        used.add(name)
        prim_path = root.AppendChild(name)
        size = collider.size()
        if collider.kind == 0:
            prim = UsdGeom.Sphere.Define(stage, prim_path)
            prim.CreateRadiusAttr(size[0])
            prim.CreateExtentAttr(_box_extent([size[0]] * 3))
        elif collider.kind == 1:
            prim = UsdGeom.Cube.Define(stage, prim_path)
            prim.CreateSizeAttr(2.0)  # a unit half-extent cube, scaled to the box
            prim.CreateExtentAttr(_box_extent([1.0] * 3))
        elif collider.kind == 2:
            prim = UsdGeom.Capsule.Define(stage, prim_path)
            prim.CreateAxisAttr(UsdGeom.Tokens.z)
            prim.CreateHeightAttr(2.0 * size[1])
            prim.CreateRadiusAttr(size[0])
            prim.CreateExtentAttr(_box_extent([size[0], size[0], size[1] + size[0]]))
        else:
            prim = UsdGeom.Mesh.Define(stage, prim_path)
            vertices = collider.vertices.astype(np.float32)
            prim.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(vertices))
            prim.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(collider.faces)))
            prim.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(collider.faces.reshape(-1).astype(np.int32)))
            prim.CreateExtentAttr([Gf.Vec3f(*vertices.min(axis=0).tolist()), Gf.Vec3f(*vertices.max(axis=0).tolist())])
        _color(prim, collider_color(collider))
        op = prim.AddTransformOp()
        scale = np.diag([*size, 1.0]) if collider.kind == 1 else np.eye(4)
        if collider.moving:
            for code, pose in enumerate(poses):
                op.Set(Gf.Matrix4d((pose @ scale).T.tolist()), code)
        else:
            op.Set(Gf.Matrix4d((poses[0] @ scale).T.tolist()))
