"""Garment patterns against an independent count, seams, named points; garment scenes and CLI."""

import numpy as np
import pytest
import warp as wp  # noqa: F401 - conftest initialises Warp

import warp_cloth as wc
from warp_cloth import cli
from warp_cloth.garments import pants_outline, shirt_outline


def _winding_inside(u, v, polygon, tolerance):
    """Independent point-in-polygon: winding number, plus 'on an edge within tolerance'."""
    winding = 0
    n = len(polygon)
    for k in range(n):
        (ua, va), (ub, vb) = polygon[k], polygon[(k + 1) % n]
        du, dv = ub - ua, vb - va
        t = max(0.0, min(1.0, ((u - ua) * du + (v - va) * dv) / (du * du + dv * dv)))
        if np.hypot(u - ua - t * du, v - va - t * dv) <= tolerance:
            return True
        cross = du * (v - va) - dv * (u - ua)
        if va <= v < vb and cross > 0:
            winding += 1
        elif vb <= v < va and cross < 0:
            winding -= 1
    return winding != 0


def _expected_counts(outline, h):
    """Particles and springs by the pattern rules, counted with plain loops."""
    poly = [tuple(p) for p in outline.vertices]
    tol = 1e-6 * h
    lo, hi = outline.vertices.min(0), outline.vertices.max(0)
    cand = {(i, j) for i in range(int(np.floor(lo[0] / h)) - 1, int(np.floor(hi[0] / h)) + 2)
            for j in range(int(np.floor(lo[1] / h)) - 1, int(np.floor(hi[1] / h)) + 2)
            if _winding_inside(i * h, j * h, poly, tol)}
    particles = set()
    for i, j in cand:
        quad = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
        if all(c in cand for c in quad) and _winding_inside((i + 0.5) * h, (j + 0.5) * h, poly, tol):
            particles.update(quad)
    counts = {}
    for kind, offsets in {"structural": [(1, 0), (0, 1)], "shear": [(1, 1), (-1, 1)],
                          "bending": [(2, 0), (0, 2)]}.items():
        c = 0
        for i, j in particles:
            for di, dj in offsets:
                if (i + di, j + dj) not in particles:
                    continue
                if kind == "bending" and (i + di // 2, j + dj // 2) not in particles:
                    continue
                if _winding_inside((i + 0.5 * di) * h, (j + 0.5 * dj) * h, poly, tol):
                    c += 1
        counts[kind] = c
    return len(particles), counts


@pytest.mark.parametrize(("make", "outline"), [
    (lambda h: wc.garments.shirt(h, layers=1, plane="xy"), shirt_outline()),
    (lambda h: wc.garments.pants(h, layers=1, plane="xy"), pants_outline()),
])
@pytest.mark.parametrize("spacing", [0.05, 0.035])
def test_pattern_counts_match_an_independent_count(make, outline, spacing):
    cloth = make(spacing)
    particles, springs = _expected_counts(outline, spacing)
    assert cloth.particle_count == particles
    for kind, count in springs.items():
        assert len(cloth.springs[kind]) == count, kind


@pytest.mark.parametrize("make", [
    lambda: wc.garments.shirt(0.04, layers=1, plane="xy"),
    lambda: wc.garments.pants(0.03, layers=1, plane="xy"),
])
def test_no_spring_crosses_a_gap_and_springs_join_lattice_neighbours(make):
    cloth = make()
    outline = cloth.outline
    x = cloth.positions[:, :2].astype(np.float64)
    h = np.linalg.norm(x[cloth.springs["structural"][0, 1]] - x[cloth.springs["structural"][0, 0]])
    for kind, factor in (("structural", 1.0), ("shear", np.sqrt(2.0)), ("bending", 2.0)):
        pairs = cloth.springs[kind]
        assert pairs.min() >= 0 and pairs.max() < cloth.particle_count
        np.testing.assert_allclose(np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1), factor * h, rtol=1e-5)
        for t in np.linspace(0.0, 1.0, 9):
            samples = x[pairs[:, 0]] * (1 - t) + x[pairs[:, 1]] * t
            assert outline.contains(samples, 1e-6 * h).all(), f"a {kind} spring leaves the outline"


def test_pants_legs_are_not_joined_below_the_crotch():
    cloth = wc.garments.pants(0.02, layers=1, plane="xy")
    x = cloth.positions
    crotch = pants_outline().vertices[2][1]
    for kind in ("structural", "shear", "bending"):
        a, b = x[cloth.springs[kind][:, 0]], x[cloth.springs[kind][:, 1]]
        low = (a[:, 1] < crotch - 0.05) & (b[:, 1] < crotch - 0.05)
        assert not np.any(low & (np.sign(a[:, 0]) * np.sign(b[:, 0]) < 0)), f"a {kind} spring joins the legs"


@pytest.mark.parametrize("make", [
    lambda: wc.garments.shirt(0.04, layers=1, plane="xy"),
    lambda: wc.garments.pants(0.04, layers=1, plane="xy"),
    lambda: wc.garments.towel(0.5, 0.3, 0.05),
])
def test_named_points_lie_on_the_outline(make):
    cloth = make()
    names = {"shirt": {"left_shoulder", "right_shoulder", "left_hem", "right_hem", "left_sleeve", "right_sleeve",
                       "collar"},
             "pants": {"waist_left", "waist_right", "left_leg", "right_leg"},
             "towel": {"top_left", "top_right", "bottom_left", "bottom_right"}}[cloth.name]
    assert set(cloth.points) == names
    from warp_cloth.garments import boundary_vertices

    border = set(boundary_vertices(cloth.faces).tolist())
    for name, index in cloth.points.items():
        assert index in border, f"{name} is not on the cloth's edge"
    if cloth.name == "towel":
        x = cloth.positions
        assert np.allclose(x[cloth.points["top_right"]], [0.5, 0.3, 0.0])


def test_two_layers_are_sewn_on_seams_and_open_at_openings():
    cloth = wc.garments.shirt(0.04, layers=2, layer_gap=0.01, plane="xy")
    n = cloth.particle_count // 2
    stitches = cloth.springs["stitch"]
    assert len(stitches) > 0 and np.all(stitches[:, 1] == stitches[:, 0] + n)
    np.testing.assert_allclose(np.linalg.norm(cloth.positions[stitches[:, 1]] - cloth.positions[stitches[:, 0]],
                                              axis=1), 0.01, rtol=1e-5)
    assert set(cloth.seams) <= {"right_side_seam", "left_side_seam", "right_sleeve_seam", "left_sleeve_seam",
                                "right_sleeve_top", "left_sleeve_top", "right_shoulder", "left_shoulder"}
    assert {"right_side_seam", "left_side_seam", "right_shoulder", "left_shoulder"} <= set(cloth.seams)
    stitched = set(stitches[:, 0].tolist())
    hem = np.flatnonzero(np.abs(cloth.positions[:n, 1]) < 1e-6)
    inner_hem = [k for k in hem if abs(cloth.positions[k, 0]) < 0.2]  # away from the side seams
    assert inner_hem and not stitched & set(inner_hem), "the hem must stay open"
    assert np.all(cloth.layer[:n] == 0) and np.all(cloth.layer[n:] == 1)


def test_pants_are_sewn_along_outseams_and_inseams():
    cloth = wc.garments.pants(0.04, layers=2)
    assert set(cloth.seams) == {"left_outseam", "right_outseam", "left_inseam", "right_inseam"}


def test_a_two_layer_shirt_hung_by_the_shoulders_keeps_its_seams_closed(device):
    from warp_cloth.experiments import garment_hanging_scene

    scene = garment_hanging_scene("shirt", spacing=0.06)
    sim = wc.Simulator(scene, dt="auto", strain_limit=0.1, device=device)
    sim.run(duration=0.3, fps=30)
    x = sim.positions()
    cloth = scene.cloth
    stitches = cloth.springs["stitch"]
    gap = np.linalg.norm(x[stitches[:, 1]] - x[stitches[:, 0]], axis=1)
    assert gap.max() <= 0.01 * 1.1 + 1e-4  # the strain limit holds stitches like any spring
    assert np.all(np.isfinite(x))
    for name in ("left_shoulder", "right_shoulder"):
        assert np.array_equal(x[cloth.points[name]], cloth.positions[cloth.points[name]])


def test_pin_by_name_and_a_clear_error_for_an_unknown_name():
    cloth = wc.garments.towel(0.3, 0.2, 0.05)
    scene = wc.Scene(cloth).pin(["top_left", 0])
    assert set(scene.pinned) == {cloth.points["top_left"], 0}
    with pytest.raises(ValueError, match=r"no point named 'collar'.*top_left"):
        scene.pin("collar")


def test_towel_keeps_the_lattice_fast_path(device):
    sim = wc.Simulator(wc.Scene(wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)),
                       device=device)
    assert sim.solver.use_lattice


def test_materials_have_the_documented_ordering():
    m = wc.materials
    assert m.SILK.density < m.COTTON.density < m.DENIM.density
    assert m.SILK.k_bending < m.COTTON.k_bending < m.DENIM.k_bending
    assert set(m.PRESETS) >= {"seed_table_i", "cotton", "denim", "silk"}


@pytest.mark.parametrize("garment", ["shirt", "pants"])
def test_cli_hangs_a_garment_and_writes_its_faces_to_usd(tmp_path, garment):
    from pxr import Usd, UsdGeom

    out = tmp_path / f"{garment}.usd"
    code = cli.main(["run", "--garment", garment, "--spacing", "0.08", "--duration", "0.1", "--out", str(out),
                     "--no-progress", "--device", "cpu"])
    assert code == 0
    stage = Usd.Stage.Open(str(out))  # keep the stage alive while its prims are used
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/{garment}"))
    counts = list(mesh.GetFaceVertexCountsAttr().Get())
    assert counts and set(counts) == {4}
    points = np.asarray(mesh.GetPointsAttr().Get(3))
    assert points.shape[0] == max(np.asarray(mesh.GetFaceVertexIndicesAttr().Get())) + 1
