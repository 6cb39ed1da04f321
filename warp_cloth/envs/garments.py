"""The environments' garments: a towel, a T-shirt or trousers lying flat on the floor, and their key points.

Shirt and pants come from warp_cloth.garments (two layers sewn at the seams, laid in the x-y plane
with the back layer on the floor); a task's ``width`` [m] is the garment's overall width (shirt:
sleeve end to sleeve end; pants: the waist) and every size of the garment's outline is scaled with
it. Key points are named points of the front layer, ordered so that entries 0, 1 lie on the left
(x < 0) and 2, 3 mirror them on the right (the half fold carries 0 onto 2 and 1 onto 3).
"""

from __future__ import annotations

import inspect

import numpy as np

from ..errors import ConfigurationError
from ..garments import pants, pants_outline, shirt, shirt_outline, towel

__all__ = ["DEFAULT_WIDTH", "GARMENTS", "KEYPOINTS", "UNFOLD_TARGETS", "build", "check_garment", "flat_size",
           "mirror_groups", "spacing_of"]

GARMENTS = ("towel", "shirt", "pants")
KEYPOINTS = {
    "towel": ("bottom_left", "top_left", "bottom_right", "top_right"),  # SoftGym's _get_key_point_idx order
    "shirt": ("left_hem", "left_shoulder", "right_hem", "right_shoulder", "left_sleeve", "right_sleeve", "collar"),
    "pants": ("left_leg", "waist_left", "right_leg", "waist_right"),
}
UNFOLD_TARGETS = {"towel": ("bottom_left", "top_left", "bottom_right", "top_right"),
                  "shirt": ("left_shoulder", "right_shoulder"), "pants": ("waist_left", "waist_right")}
"""The named points an unfolded garment hangs by: any two of them (towel: two corners, adjacent or diagonal)."""
DEFAULT_WIDTH = {"towel": 0.3, "shirt": 0.5, "pants": 0.3}  # [m]; small so CPU episodes take seconds
LAYER_GAP = 0.01  # [m] between a garment's front and back layers (warp_cloth.garments' default)


def _defaults(outline) -> dict:
    return {k: p.default for k, p in inspect.signature(outline).parameters.items()}


def _natural_width(garment: str) -> float:
    if garment == "shirt":
        s = _defaults(shirt_outline)
        return s["body_width"] + 2.0 * s["sleeve_length"]
    return _defaults(pants_outline)["waist_width"]


def flat_size(garment: str, width: float, height: float) -> tuple:
    """(width, length) [m] of the flat garment ``build`` makes from a task's ``width`` and ``height``."""
    if garment == "towel":
        return width, height
    length = _defaults(shirt_outline)["body_length"] if garment == "shirt" else _defaults(pants_outline)["length"]
    return width, width * length / _natural_width(garment)


def check_garment(garment) -> str:
    if garment not in GARMENTS:
        raise ConfigurationError(f"garment must be one of {list(GARMENTS)}, got {garment!r}")
    return garment


def build(garment: str, width: float, height: float, spacing: float, material):
    """A garment flat on the floor (its lowest layer resting at z = thickness / 2), centred on the origin.

    width, height [m]: the towel's sides (height is the towel's only); spacing [m]: the lattice step.
    Every returned cloth has ``env_spacing`` [m], the lattice step it was built with.
    """
    if garment == "towel":
        cloth = towel(width, height, spacing, material=material)
        x = cloth._rest_positions
        offset = np.array([-0.5 * (x[:, 0].min() + x[:, 0].max()), -0.5 * (x[:, 1].min() + x[:, 1].max()),
                           0.5 * material.thickness])
        cloth = type(cloth)(x + offset, springs=cloth.springs, material=material, areas=cloth.areas,
                            faces=cloth.faces, name=cloth.name, lattice=cloth.lattice, points=cloth.points)
        cloth.env_spacing = 0.5 * (cloth.lattice.spacing_i + cloth.lattice.spacing_j)
        return cloth
    factor = width / _natural_width(garment)
    make, outline = (shirt, shirt_outline) if garment == "shirt" else (pants, pants_outline)
    sizes = {k: v * factor for k, v in _defaults(outline).items()}
    flat = make(spacing, material=material, plane="xy", **sizes)
    x = flat._rest_positions
    origin = (-0.5 * (x[:, 0].min() + x[:, 0].max()), -0.5 * (x[:, 1].min() + x[:, 1].max()),
              0.5 * LAYER_GAP + 0.5 * material.thickness)
    cloth = make(spacing, material=material, plane="xy", origin=origin, **sizes)
    cloth.env_spacing = float(spacing)
    return cloth


def spacing_of(cloth) -> float:
    """The lattice step [m] a garment of ``build`` was made with."""
    return float(cloth.env_spacing)


def mirror_groups(cloth) -> tuple:
    """SoftGym's fold halves for a garment symmetric about x = 0 (its flat, centred rest shape).

    Group a: the particles with x < -spacing / 4; group b: for each, the particle of the same layer
    nearest to its mirror image (-x, y). Returns two index arrays of one length.
    """
    x = cloth.positions.astype(np.float64)
    layer = getattr(cloth, "layer", np.zeros(len(x), dtype=np.int8))
    a = np.flatnonzero(x[:, 0] < -0.25 * spacing_of(cloth))
    mirrored = x[a] * np.array([-1.0, 1.0, 1.0])
    distance = np.linalg.norm(mirrored[:, None, :] - x[None, :, :], axis=2)
    distance[layer[a][:, None] != layer[None, :]] = np.inf
    return a, np.argmin(distance, axis=1)
