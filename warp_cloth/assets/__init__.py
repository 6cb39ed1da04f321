"""Small example meshes shipped with the package, so every README example runs as written.

``wc.assets.path("bowl.obj")`` gives a shipped file's path; ``wc.assets.names()`` lists them:

- ``tshirt.obj``: a one-layer T-shirt, 189 vertices 5 cm apart (quads), upright in the xz plane, its hem on
  z = 0, 0.5 m across the sleeves: load it with ``wc.Cloth.from_mesh``.
- ``bowl.obj``: a closed bowl, 24 cm across, 7 cm high, 1 cm walls, standing on z = 0 (576 triangles,
  outward normals): a ``wc.colliders.Mesh``.

``python -m warp_cloth.assets._make`` rebuilds them from the library's own garment pattern and trimesh.
"""

from pathlib import Path

from ..errors import ConfigurationError

__all__ = ["names", "path"]

_HERE = Path(__file__).resolve().parent


def names() -> list:
    """The shipped asset files' names, sorted."""
    return sorted(p.name for p in _HERE.iterdir() if p.suffix == ".obj")


def path(name: str) -> Path:
    """The absolute path of the shipped asset ``name`` (e.g. ``"bowl.obj"``)."""
    if not isinstance(name, str) or name not in names():
        raise ConfigurationError(f"name must be one of the shipped assets {names()}, got {name!r}")
    return _HERE / name
