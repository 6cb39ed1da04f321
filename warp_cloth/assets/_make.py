"""Rebuild the shipped example meshes: ``python -m warp_cloth.assets._make`` (writes them beside this file).

``tshirt.obj``: a one-layer T-shirt from ``wc.garments.shirt`` at 5 cm spacing, upright in the xz plane, its
hem at z = 0 (189 vertices, quads). ``bowl.obj``: a closed bowl (outer radius 12 cm, 7 cm high, 1 cm walls),
a surface of revolution about +z standing on z = 0, outward normals, so it has an inside for a Mesh collider.
"""

from pathlib import Path

import numpy as np

__all__ = []

HERE = Path(__file__).resolve().parent
SECTIONS = 24


def bowl_profile() -> np.ndarray:
    """The bowl's cross-section (radius, height) [m], from the outer base's centre round to the inner floor's."""
    outer = [(0.06 + 0.06 * np.sin(a), 0.07 * (1 - np.cos(a))) for a in np.linspace(0, np.pi / 2, 6)]
    inner = [(0.05 + 0.06 * np.sin(a), 0.01 + 0.06 * (1 - np.cos(a))) for a in np.linspace(np.pi / 2, 0, 6)]
    return np.array([(0.0, 0.0), *outer, *inner, (0.0, 0.01)])


def bowl():
    """The bowl as a watertight trimesh with outward normals."""
    import trimesh

    mesh = trimesh.creation.revolve(bowl_profile(), sections=SECTIONS)
    if mesh.volume < 0:  # the profile's direction sets the winding: make the normals point out
        mesh.invert()
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


def tshirt():
    """The one-layer T-shirt Cloth, hem at z = 0."""
    import warp_cloth as wc

    return wc.garments.shirt(spacing=0.05, layers=1, origin=(0.0, 0.0, 0.0), plane="xz")


def main(folder: Path = HERE) -> None:
    """Write bowl.obj and tshirt.obj into ``folder``."""
    import warp_cloth as wc

    folder = Path(folder)
    (folder / "bowl.obj").write_text(bowl().export(file_type="obj", digits=5, include_normals=False))
    wc.meshes.export_mesh(folder / "tshirt.obj", tshirt())
    print(f"wrote {folder / 'bowl.obj'} and {folder / 'tshirt.obj'}")


if __name__ == "__main__":
    main()
