"""Meshes in and out through trimesh: any triangle or quad mesh becomes a Cloth; frames go out as mesh files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._atomic import atomic_path
from ._validate import check_bool, check_identifier
from .cloth import Cloth
from .errors import ConfigurationError
from .materials import COTTON, Material

__all__ = ["EXPORT_SUFFIXES", "MESH_SUFFIXES", "cloth_from_mesh", "export_mesh", "triangles"]

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
EXPORT_SUFFIXES = (".obj", ".ply", ".glb", ".stl", ".off")
# A triangle pair is read as a split quad when the angles facing the shared edge are this close to 90 deg.
_QUAD_ANGLE_TOLERANCE = np.deg2rad(10.0)


def _load_trimesh(source):
    import trimesh  # lazy: only mesh users pay for the import

    if isinstance(source, trimesh.Trimesh):
        return source.copy()
    path = Path(source)
    if not path.is_file():
        raise ConfigurationError(f"mesh file {path} does not exist")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ConfigurationError(f"mesh file {path} has suffix {path.suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as error:  # trimesh raises many types for broken files
        raise ConfigurationError(f"cannot read mesh {path}: {type(error).__name__}: {error}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ConfigurationError(f"mesh {path} holds no triangles or quads")
    return mesh


def _repair(mesh, label: str):
    """Merge duplicate vertices, drop degenerate and repeated faces; reject what cannot be fixed."""
    if not np.all(np.isfinite(mesh.vertices)):
        raise ConfigurationError(f"mesh {label} has NaN or infinite vertex coordinates")
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise ConfigurationError(f"mesh {label} has only degenerate faces (zero area)")
    edges = np.sort(mesh.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    shared = int(np.count_nonzero(counts > 2))
    if shared:
        raise ConfigurationError(
            f"mesh {label} is non-manifold: {shared} edge(s) are shared by more than two faces; a cloth must be "
            "a surface where each edge joins at most two faces (split or clean the mesh first)"
        )
    return mesh


def _split_quads(mesh) -> np.ndarray:
    """Face-adjacency rows that are a quad split along its diagonal (both angles facing it near 90 deg)."""
    adjacency = mesh.face_adjacency
    if len(adjacency) == 0:
        return np.zeros(0, dtype=np.int64)
    shared = mesh.face_adjacency_edges
    opposite = mesh.face_adjacency_unshared
    x = mesh.vertices

    def angle_at(apex):
        a = x[shared[:, 0]] - x[apex]
        b = x[shared[:, 1]] - x[apex]
        cosine = (a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        return np.arccos(np.clip(cosine, -1.0, 1.0))

    right = (np.abs(angle_at(opposite[:, 0]) - 0.5 * np.pi) < _QUAD_ANGLE_TOLERANCE) & (
        np.abs(angle_at(opposite[:, 1]) - 0.5 * np.pi) < _QUAD_ANGLE_TOLERANCE
    )
    rows, used = [], np.zeros(len(mesh.faces), dtype=bool)
    for row in np.flatnonzero(right):  # each triangle belongs to at most one quad
        f0, f1 = adjacency[row]
        if not used[f0] and not used[f1]:
            used[f0] = used[f1] = True
            rows.append(row)
    return np.asarray(rows, dtype=np.int64)


def cloth_from_mesh(source, *, material: Material = COTTON, name: str = "mesh", quads: bool = True) -> Cloth:
    """A Cloth from a triangle or quad mesh (a trimesh.Trimesh or a file: OBJ, PLY, STL, GLB, OFF).

    Mesh edges become structural springs. The two vertices facing each shared edge become a
    bending spring. With ``quads``, a triangle pair that is a quad split along its diagonal (both
    angles facing the diagonal within 10 deg of a right angle) gives its two diagonals as shear
    springs instead. Duplicate vertices are merged and degenerate faces dropped; non-manifold
    meshes are rejected. Each vertex carries a third of its triangles' area, so its mass is
    ``material.density`` times that.
    """
    if not isinstance(material, Material):
        raise ConfigurationError(f"material must be a warp_cloth.Material, got {type(material).__name__}")
    check_identifier("name", name)
    check_bool("quads", quads)
    mesh = _repair(_load_trimesh(source), str(source) if not hasattr(source, "vertices") else "(trimesh)")
    edges = np.sort(mesh.edges_unique, axis=1)
    opposite = np.sort(mesh.face_adjacency_unshared, axis=1)
    shared = np.sort(mesh.face_adjacency_edges, axis=1)
    quad_rows = _split_quads(mesh) if quads else np.zeros(0, dtype=np.int64)
    is_quad = np.zeros(len(opposite), dtype=bool)
    is_quad[quad_rows] = True
    diagonals = {tuple(e) for e in shared[is_quad]}
    structural = np.array([e for e in map(tuple, edges) if e not in diagonals], dtype=np.int32).reshape(-1, 2)
    shear = np.concatenate([shared[is_quad], opposite[is_quad]]).astype(np.int32)
    bending = np.unique(opposite[~is_quad], axis=0).astype(np.int32).reshape(-1, 2)
    areas = np.zeros(len(mesh.vertices))
    for corner in range(3):
        np.add.at(areas, mesh.faces[:, corner], mesh.area_faces / 3.0)
    if np.any(areas <= 0.0):
        raise ConfigurationError(f"mesh {name}: {int(np.count_nonzero(areas <= 0))} vertices belong to no face")
    return Cloth(
        np.asarray(mesh.vertices, dtype=np.float64),
        springs={"structural": structural, "shear": shear, "bending": bending},
        material=material, areas=areas, faces=np.asarray(mesh.faces, dtype=np.int32), name=name,
    )


def triangles(faces: np.ndarray) -> np.ndarray:
    """Faces as triangles: quads (f, 4) split along their 0-2 diagonal, (2f, 3); triangles as they are."""
    faces = np.asarray(faces)
    if faces.shape[1] == 3:
        return faces
    return np.concatenate([faces[:, [0, 1, 2]], faces[:, [0, 2, 3]]])


def export_mesh(path, cloth: Cloth, positions=None) -> None:
    """Write the cloth at ``positions`` (n, 3) [m] (default: its rest shape) as a mesh file, whole or not at all.

    The format follows the suffix: .obj, .ply, .glb, .stl or .off. Quads are split into triangles.
    """
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in EXPORT_SUFFIXES:
        raise ConfigurationError(f"cannot export {path}: use one of {', '.join(EXPORT_SUFFIXES)}")
    if cloth.faces is None:
        raise ConfigurationError(f"cloth {cloth.name!r} has no faces to export")
    x = cloth.positions if positions is None else np.asarray(positions, dtype=np.float64)
    if x.shape != (cloth.particle_count, 3) or not np.all(np.isfinite(x)):
        raise ConfigurationError(f"positions must be a finite ({cloth.particle_count}, 3) array")
    mesh = trimesh.Trimesh(vertices=x, faces=triangles(cloth.faces), process=False)
    with atomic_path(path) as temporary:
        mesh.export(temporary, file_type=path.suffix.lower().lstrip("."))
