"""Garment patterns: a flat outline filled with a quadrangular lattice, one or two layers sewn together.

Each pattern is drawn in its own 2D frame (u across, v up; the hem at v = 0, centred on u = 0)
and placed in the world by ``origin`` (where (u, v) = (0, 0) goes) and ``plane``: "xy" lies flat
(u along +x, v along +y), "xz" hangs upright (u along +x, v along +z).

Inside the outline, particles sit on a square lattice of the given spacing. A spring of the
lattice exists only where both ends exist and it does not cross a gap in the outline (its
midpoint is inside; a bending spring also needs its middle particle). Two-layer garments are a
front and a back panel of the same outline, ``layer_gap`` apart, joined by ``stitch`` springs
along the seams, with the openings (neck, hem, cuffs, waist, leg hems) left open.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._memory import check_cloth_fits
from ._validate import check_choice, check_identifier, check_int, finite_vector, positive_float
from .cloth import Cloth
from .errors import ConfigurationError
from .materials import COTTON, DENIM, Material

__all__ = [
    "Outline", "boundary_vertices", "fill_outline", "pants", "pants_outline", "pattern_cloth", "shirt",
    "shirt_outline", "towel",
]

# Placement axes (u, v) for each plane.
_PLANE_AXES = {
    "xy": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "xz": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "yz": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
}
# Lattice neighbour offsets (di, dj) looking forward, by spring type.
_FORWARD_OFFSETS = {
    "structural": ((1, 0), (0, 1)),
    "shear": ((1, 1), (-1, 1)),
    "bending": ((2, 0), (0, 2)),
}


@dataclass(frozen=True)
class Outline:
    """A garment outline: a simple polygon, counter-clockwise, in metres.

    ``edge_labels[k]`` names the edge from vertex k to vertex k + 1 (a seam such as
    "left_side_seam", or an opening); ``openings`` lists the labels left open when two layers
    are sewn; ``points`` names particles by their (u, v) place on the outline.
    """

    vertices: np.ndarray
    edge_labels: tuple
    openings: frozenset
    points: dict

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices, np.roll(self.vertices, -1, axis=0)

    def contains(self, uv: np.ndarray, tolerance: float) -> np.ndarray:
        """Points (n, 2) inside the polygon or within ``tolerance`` [m] of its boundary."""
        a, b = self.edges()
        u, v = uv[:, 0:1], uv[:, 1:2]
        crosses = ((a[:, 1] > v) != (b[:, 1] > v)) & (
            u < (b[:, 0] - a[:, 0]) * (v - a[:, 1]) / np.where(b[:, 1] != a[:, 1], b[:, 1] - a[:, 1], 1.0) + a[:, 0]
        )
        inside = (np.count_nonzero(crosses, axis=1) % 2) == 1
        return inside | (self.distance(uv)[0] <= tolerance)

    def distance(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance [m] from each point (n, 2) to the outline, and the index of the nearest edge."""
        a, b = self.edges()
        ab = b - a
        t = np.clip(((uv[:, None, :] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None], 0.0, 1.0)
        nearest = a[None] + t[..., None] * ab[None]
        d = np.linalg.norm(uv[:, None, :] - nearest, axis=-1)
        return d.min(axis=1), d.argmin(axis=1)


def fill_outline(outline: Outline, spacing: float) -> dict:
    """Lattice particles, springs and quads inside an outline (one layer, 2D).

    Returns a dict with ``uv`` (n, 2), ``lattice_index`` (n, 2) integer (i, j), ``springs`` by type,
    ``faces`` (f, 4). A particle in no quad is dropped (it would carry no area and no mass).
    """
    tolerance = 1.0e-6 * spacing
    low = outline.vertices.min(axis=0)
    high = outline.vertices.max(axis=0)
    cells = int(np.prod(np.floor((high - low) / spacing) + 2))
    # Python sets and tuples of the corners cost about four times a lattice's numpy arrays.
    check_cloth_fits(f"a garment at spacing {spacing:g} m ({cells} lattice points)", 4 * cells)
    i_range = np.arange(int(np.floor(low[0] / spacing + 1e-9)), int(np.floor(high[0] / spacing + 1e-9)) + 1)
    j_range = np.arange(int(np.floor(low[1] / spacing + 1e-9)), int(np.floor(high[1] / spacing + 1e-9)) + 1)
    jj, ii = np.meshgrid(j_range, i_range, indexing="ij")
    ij = np.stack([ii.reshape(-1), jj.reshape(-1)], axis=1)
    keep = outline.contains(ij * spacing, tolerance)

    # quads: all four corners kept and the centre inside
    keep_set = {tuple(c) for c in ij[keep]}
    corners = ij[keep]
    quads = []
    for i, j in corners:
        quad = ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1))
        if all(c in keep_set for c in quad):
            quads.append(quad)
    if quads:
        centres = np.array([[q[0][0] + 0.5, q[0][1] + 0.5] for q in quads]) * spacing
        quads = [q for q, inside in zip(quads, outline.contains(centres, tolerance), strict=True) if inside]
    if not quads:
        raise ConfigurationError(
            f"the outline holds no lattice cell at spacing {spacing} m: make the spacing smaller than the garment"
        )
    used = sorted({c for q in quads for c in q}, key=lambda c: (c[1], c[0]))
    keep_map = {c: k for k, c in enumerate(used)}
    lattice_index = np.array(used, dtype=np.int64)
    faces = np.array([[keep_map[c] for c in q] for q in quads], dtype=np.int32)
    existing = keep_map.get

    springs = {}
    for spring_type, offsets in _FORWARD_OFFSETS.items():
        pairs = []
        for di, dj in offsets:
            for (i, j), k in keep_map.items():
                other = existing((i + di, j + dj))
                if other is None:
                    continue
                if spring_type == "bending" and existing((i + di // 2, j + dj // 2)) is None:
                    continue
                pairs.append((k, other, (i + 0.5 * di) * spacing, (j + 0.5 * dj) * spacing))
        if pairs:
            pairs = np.array(pairs)
            inside = outline.contains(pairs[:, 2:4], tolerance)
            springs[spring_type] = pairs[inside, :2].astype(np.int32)
        else:
            springs[spring_type] = np.zeros((0, 2), dtype=np.int32)
    return {"uv": lattice_index * spacing, "lattice_index": lattice_index, "springs": springs, "faces": faces}


def boundary_vertices(faces: np.ndarray) -> np.ndarray:
    """Vertices on the border of a polygon mesh (on an edge that only one face uses), sorted."""
    corners = faces.shape[1]
    edges = np.concatenate([faces[:, [k, (k + 1) % corners]] for k in range(corners)])
    edges = np.sort(edges, axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return np.unique(unique[counts == 1])


def pattern_cloth(
    outline: Outline,
    spacing: float,
    *,
    material: Material,
    origin=(0.0, 0.0, 0.0),
    plane: str = "xz",
    layers: int = 1,
    layer_gap: float = 0.01,
    name: str = "garment",
) -> Cloth:
    """A Cloth from an outline: one layer, or two (front at +gap/2, back at -gap/2 along the normal).

    Named points refer to the front layer; with two layers, ``<name>_back`` names the back one.
    ``cloth.layer`` (n,) tells each particle's layer (0 front, 1 back); ``cloth.seams`` maps each
    seam label to its stitch springs (rows of ``cloth.springs["stitch"]``).
    """
    spacing = positive_float("spacing", spacing)
    plane = check_choice("plane", plane, sorted(_PLANE_AXES))
    layers = check_int("layers", layers, low=1, high=2)
    check_identifier("name", name)
    _check_material(material)
    layer_gap = positive_float("layer_gap", layer_gap)
    origin = np.asarray(finite_vector("origin", origin))
    panel = fill_outline(outline, spacing)
    axis_u, axis_v = (np.asarray(a) for a in _PLANE_AXES[plane])
    normal = np.cross(axis_u, axis_v)
    flat = origin + panel["uv"][:, 0:1] * axis_u + panel["uv"][:, 1:2] * axis_v
    n = len(flat)

    # The panel's edge: particles on quad edges used by one quad only (the clipped lattice's border).
    _, nearest_edge = outline.distance(panel["uv"])
    on_outline = np.zeros(n, dtype=bool)
    on_outline[boundary_vertices(panel["faces"])] = True
    border = np.flatnonzero(on_outline)
    points = {}
    for label, uv in outline.points.items():
        d = np.linalg.norm(panel["uv"][border] - np.asarray(uv), axis=1)
        points[label] = int(border[np.argmin(d)])

    if layers == 1:
        positions, springs, faces, layer = flat, panel["springs"], panel["faces"], np.zeros(n, dtype=np.int8)
        seams = {}
    else:
        offset = 0.5 * layer_gap * normal
        positions = np.concatenate([flat + offset, flat - offset])
        springs = {t: np.concatenate([p, p + n]) for t, p in panel["springs"].items()}
        back_faces = panel["faces"][:, ::-1] + n  # reversed, so the back panel's normal faces outward
        faces = np.concatenate([panel["faces"], back_faces])
        layer = np.concatenate([np.zeros(n, dtype=np.int8), np.ones(n, dtype=np.int8)])
        labels = np.asarray(outline.edge_labels)[nearest_edge]
        sewn = on_outline & ~np.isin(labels, list(outline.openings))
        stitched = np.flatnonzero(sewn)
        springs["stitch"] = np.stack([stitched, stitched + n], axis=1).astype(np.int32)
        seams = {str(label): np.flatnonzero(labels[stitched] == label) for label in np.unique(labels[stitched])}
        points.update({f"{label}_back": index + n for label, index in list(points.items())})
    cloth = Cloth(positions, springs=springs, material=material, faces=faces, name=name, points=points)
    cloth.layer = layer
    cloth.seams = seams
    cloth.outline = outline
    return cloth


def _check_material(material) -> None:
    if not isinstance(material, Material):
        raise ConfigurationError(f"material must be a warp_cloth.Material, got {type(material).__name__}")


def _check_sizes(**sizes) -> dict:
    return {name: positive_float(name, value) for name, value in sizes.items()}


def towel(
    width: float = 0.6,
    height: float = 0.4,
    spacing: float = 0.02,
    *,
    material: Material = COTTON,
    origin=(0.0, 0.0, 0.0),
    plane: str = "xy",
    name: str = "towel",
) -> Cloth:
    """A single-layer rectangular towel, ``width`` x ``height`` [m], as a regular lattice.

    The lattice spacing is adjusted (by less than half a spacing) so both edges are rows of
    particles. Named points: ``top_left``, ``top_right``, ``bottom_left``, ``bottom_right``
    (bottom is the first row, v = 0). It keeps the lattice kernels' fast path.
    """
    sizes = _check_sizes(width=width, height=height, spacing=spacing)
    plane = check_choice("plane", plane, sorted(_PLANE_AXES))
    check_identifier("name", name)
    _check_material(material)
    if sizes["spacing"] > min(sizes["width"], sizes["height"]):
        raise ConfigurationError(f"spacing ({sizes['spacing']} m) must not exceed the towel's width and height "
                                 f"({sizes['width']} x {sizes['height']} m): a towel needs two rows each way")
    nx = max(2, round(sizes["width"] / sizes["spacing"]) + 1)
    ny = max(2, round(sizes["height"] / sizes["spacing"]) + 1)
    flat = Cloth.grid(nx=nx, ny=ny, spacing=(sizes["width"] / (nx - 1), sizes["height"] / (ny - 1)),
                      material=material, plane="xy")
    axis_u, axis_v = (np.asarray(a) for a in _PLANE_AXES[plane])
    uv = flat._rest_positions
    positions = np.asarray(finite_vector("origin", origin)) + uv[:, 0:1] * axis_u + uv[:, 1:2] * axis_v
    cloth = Cloth(positions, springs=flat.springs, material=material, areas=flat.areas, faces=flat.faces,
                  name=name, lattice=flat.lattice, points=flat.points)  # v runs up: row 0 is the bottom
    cloth.layer = np.zeros(cloth.particle_count, dtype=np.int8)
    cloth.seams = {}
    return cloth


def shirt_outline(
    *,
    body_width: float = 0.5,
    body_length: float = 0.7,
    armhole: float = 0.22,
    sleeve_length: float = 0.22,
    cuff_width: float = 0.16,
    sleeve_drop: float = 0.08,
    neck_width: float = 0.18,
    neck_depth: float = 0.07,
) -> Outline:
    """A T-shirt panel: body plus two sleeves sloping down, with a V-neck notch. Sizes in metres.

    ``armhole`` is the sleeve's width where it meets the body, ``cuff_width`` at its end;
    ``sleeve_drop`` is how far the sleeve's top edge falls over its length.
    """
    s = _check_sizes(body_width=body_width, body_length=body_length, armhole=armhole, sleeve_length=sleeve_length,
                     cuff_width=cuff_width, sleeve_drop=sleeve_drop, neck_width=neck_width, neck_depth=neck_depth)
    w, length = 0.5 * s["body_width"], s["body_length"]
    if s["armhole"] >= length or s["neck_width"] >= s["body_width"] or s["neck_depth"] >= length - s["armhole"]:
        raise ConfigurationError("shirt sizes do not fit: armhole < body_length, neck_width < body_width and "
                                 "neck_depth < body_length - armhole are needed")
    sl, cuff, drop = s["sleeve_length"], s["cuff_width"], s["sleeve_drop"]
    nw, nd = 0.5 * s["neck_width"], s["neck_depth"]
    armpit = length - s["armhole"]
    vertices = [
        (-w, 0.0), (w, 0.0),                                  # hem
        (w, armpit), (w + sl, length - drop - cuff),          # right side seam, right sleeve underarm
        (w + sl, length - drop), (w, length),                 # right cuff, right sleeve top
        (nw, length), (0.0, length - nd), (-nw, length),      # right shoulder, neck (two edges)
        (-w, length), (-w - sl, length - drop),               # left shoulder, left sleeve top
        (-w - sl, length - drop - cuff), (-w, armpit),        # left cuff, left sleeve underarm
    ]
    labels = ("hem", "right_side_seam", "right_sleeve_seam", "right_cuff", "right_sleeve_top", "right_shoulder",
              "neck", "neck", "left_shoulder", "left_sleeve_top", "left_cuff", "left_sleeve_seam", "left_side_seam")
    points = {
        "left_shoulder": (-w, length), "right_shoulder": (w, length),
        "left_hem": (-w, 0.0), "right_hem": (w, 0.0),
        "left_sleeve": (-w - sl, length - drop - 0.5 * cuff), "right_sleeve": (w + sl, length - drop - 0.5 * cuff),
        "collar": (0.0, length - nd),
    }
    return Outline(np.asarray(vertices, dtype=np.float64), labels,
                   frozenset({"hem", "neck", "left_cuff", "right_cuff"}), points)


def shirt(
    spacing: float = 0.025,
    *,
    layers: int = 2,
    layer_gap: float = 0.01,
    material: Material = COTTON,
    origin=(0.0, 0.0, 0.0),
    plane: str = "xz",
    name: str = "shirt",
    **sizes,
) -> Cloth:
    """A T-shirt: body and two sleeves; by default two layers sewn at the sides, sleeves and shoulders.

    Sizes (see ``shirt_outline``) default to an adult medium. Named points: ``left_shoulder``,
    ``right_shoulder``, ``left_hem``, ``right_hem``, ``left_sleeve``, ``right_sleeve``, ``collar``.
    """
    return pattern_cloth(shirt_outline(**sizes), spacing, material=material, origin=origin, plane=plane,
                         layers=layers, layer_gap=layer_gap, name=name)


def pants_outline(
    *,
    waist_width: float = 0.42,
    length: float = 1.0,
    rise: float = 0.3,
    leg_width: float = 0.17,
) -> Outline:
    """A trouser panel: a waist band and two legs parted from the crotch down. Sizes in metres.

    ``rise`` is the crotch depth below the waist; ``leg_width`` each leg's width at the hem.
    """
    s = _check_sizes(waist_width=waist_width, length=length, rise=rise, leg_width=leg_width)
    w, length, rise, leg = 0.5 * s["waist_width"], s["length"], s["rise"], s["leg_width"]
    if leg >= w or rise >= length:
        raise ConfigurationError("pants sizes do not fit: leg_width < waist_width / 2 and rise < length are needed")
    vertices = [(-w, 0.0), (-w + leg, 0.0), (0.0, length - rise), (w - leg, 0.0), (w, 0.0), (w, length), (-w, length)]
    labels = ("left_leg_hem", "left_inseam", "right_inseam", "right_leg_hem", "right_outseam", "waist",
              "left_outseam")
    points = {
        "waist_left": (-w, length), "waist_right": (w, length),
        "left_leg": (-w + 0.5 * leg, 0.0), "right_leg": (w - 0.5 * leg, 0.0),
    }
    return Outline(np.asarray(vertices, dtype=np.float64), labels,
                   frozenset({"waist", "left_leg_hem", "right_leg_hem"}), points)


def pants(
    spacing: float = 0.025,
    *,
    layers: int = 2,
    layer_gap: float = 0.01,
    material: Material = DENIM,
    origin=(0.0, 0.0, 0.0),
    plane: str = "xz",
    name: str = "pants",
    **sizes,
) -> Cloth:
    """Trousers: waist and two legs; by default two layers sewn along the outseams and inseams.

    Sizes (see ``pants_outline``) default to an adult medium. Named points: ``waist_left``,
    ``waist_right``, ``left_leg``, ``right_leg`` (the middle of each leg's hem).
    """
    return pattern_cloth(pants_outline(**sizes), spacing, material=material, origin=origin, plane=plane,
                         layers=layers, layer_gap=layer_gap, name=name)
