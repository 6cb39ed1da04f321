"""Mesh import and export through trimesh."""

import numpy as np
import pytest
import trimesh

import warp_cloth as wc
from warp_cloth.meshes import export_mesh


def _pairs(array):
    return {tuple(sorted(p)) for p in np.asarray(array).tolist()}


def _triangulated_grid(nx, ny, h):
    """A grid the way a mesh tool makes one: vertices row by row, two triangles per cell."""
    jj, ii = np.mgrid[0:ny, 0:nx]
    vertices = np.stack([ii.reshape(-1) * h, jj.reshape(-1) * h, np.zeros(nx * ny)], axis=1)
    faces = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a, b, c, d = j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i
            faces += [[a, b, c], [a, c, d]]
    return trimesh.Trimesh(vertices, np.array(faces), process=False)


def test_a_trimesh_grid_reproduces_the_lattice_structural_and_shear_springs():
    nx, ny, h = 6, 4, 0.05
    imported = wc.Cloth.from_mesh(_triangulated_grid(nx, ny, h), material=wc.materials.COTTON)
    lattice = wc.Cloth.grid(nx=nx, ny=ny, spacing=h, material=wc.materials.COTTON)
    assert imported.particle_count == nx * ny
    np.testing.assert_allclose(imported.positions, lattice.positions, atol=1e-7)
    assert _pairs(imported.springs["structural"]) == _pairs(lattice.springs["structural"])
    assert _pairs(imported.springs["shear"]) == _pairs(lattice.springs["shear"])
    # mass spread by vertex area: the total is density x area; corners carry less than inner vertices
    assert imported.total_mass == pytest.approx(wc.materials.COTTON.density * (nx - 1) * (ny - 1) * h * h)
    np.testing.assert_allclose(imported.masses.sum(), lattice.masses.sum(), rtol=1e-6)


def test_bending_springs_join_the_vertices_facing_each_shared_edge():
    # two triangles (not a right-angled quad): one shared edge, one bending spring
    mesh = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0.5, 0.8, 0], [0.5, -0.8, 0]], [[0, 1, 2], [1, 0, 3]],
                           process=False)
    cloth = wc.Cloth.from_mesh(mesh)
    assert _pairs(cloth.springs["bending"]) == {(2, 3)}
    assert len(cloth.springs["structural"]) == 5 and len(cloth.springs["shear"]) == 0


def test_duplicate_vertices_are_merged(tmp_path):
    # a quad stored as two triangles that do not share vertex indices (6 vertices, 4 distinct)
    vertices = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0], [1, 1, 0], [0, 1, 0]]
    mesh = trimesh.Trimesh(vertices, [[0, 1, 2], [3, 4, 5]], process=False)
    cloth = wc.Cloth.from_mesh(mesh)
    assert cloth.particle_count == 4
    assert len(cloth.springs["structural"]) == 4 and len(cloth.springs["shear"]) == 2


@pytest.mark.parametrize(("content", "message"), [
    ("this is not an obj file\nf 1 2 3\n", "cannot read mesh|holds no triangles"),
    ("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "degenerate|holds no triangles"),
])
def test_a_broken_file_fails_with_a_clear_error(tmp_path, content, message):
    path = tmp_path / "broken.obj"
    path.write_text(content)
    with pytest.raises(ValueError, match=message):
        wc.Cloth.from_mesh(path)


def test_missing_and_non_manifold_meshes_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        wc.Cloth.from_mesh(tmp_path / "nothing.obj")
    with pytest.raises(ValueError, match="suffix"):
        wc.Cloth.from_mesh(__file__)
    fan = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]],
                          [[0, 1, 2], [0, 1, 3], [0, 1, 4]], process=False)
    with pytest.raises(ValueError, match="non-manifold"):
        wc.Cloth.from_mesh(fan)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb", ".off", ".stl"])
def test_export_and_reimport_gives_the_same_vertices(tmp_path, suffix):
    cloth = wc.garments.shirt(0.06, layers=1, plane="xy", origin=(0.1, -0.2, 0.3))
    path = tmp_path / f"shirt{suffix}"
    export_mesh(path, cloth)
    back = wc.Cloth.from_mesh(path, quads=True)
    assert back.particle_count == cloth.particle_count
    # the same set of points (file formats may reorder or merge), within float32 rounding
    ours = np.round(cloth.positions.astype(np.float64), 5)
    theirs = np.round(back.positions.astype(np.float64), 5)
    assert _pairs_of_rows(ours) == _pairs_of_rows(theirs)
    assert _pairs(back.springs["structural"]) and len(back.springs["structural"]) == len(cloth.springs["structural"])


def _pairs_of_rows(array):
    return {tuple(row) for row in array.tolist()}


def test_any_frame_of_a_run_exports_as_a_mesh(device, tmp_path):
    cloth = wc.garments.towel(0.2, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)
    scene = wc.Scene(cloth).pin(["top_left", "top_right"])
    sim = wc.Simulator(scene, dt=1e-3, device=device)
    result = sim.run(duration=0.2, fps=10, keep_frames=True)
    assert len(result.positions) == 3
    result.export_mesh(tmp_path / "first.ply", frame=0)
    result.export_mesh(tmp_path / "last.obj")
    first = trimesh.load(tmp_path / "first.ply", process=False)
    last = trimesh.load(tmp_path / "last.obj", process=False)
    np.testing.assert_allclose(first.vertices, cloth.positions, atol=1e-6)
    np.testing.assert_allclose(last.vertices, sim.positions(), atol=1e-6)
    with pytest.raises(ValueError, match="keep_frames"):
        sim.run(duration=0.1, fps=10).export_mesh(tmp_path / "x.obj")
    with pytest.raises(ValueError, match="export"):
        sim.export_mesh(tmp_path / "x.usd")
