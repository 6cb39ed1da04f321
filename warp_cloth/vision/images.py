"""Images on disk: silhouettes as 8-bit PNG (0/255) and depth images as 16-bit PNG in millimetres.

Pillow is imported only when an image is read or written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..errors import ConfigurationError

__all__ = ["read_png", "write_png"]


def write_png(path, image, *, depth_scale: float = 1000.0) -> None:
    """Write a silhouette (bool) as 8-bit 0/255, or a depth image [m] as 16-bit millimetres; whole or not at all."""
    from PIL import Image

    array = np.asarray(image)
    if array.dtype == bool:
        picture = Image.fromarray(array.astype(np.uint8) * 255, mode="L")
    else:
        picture = Image.fromarray(np.clip(np.round(array * depth_scale), 0, 65535).astype(np.uint16))
    with atomic_path(path) as temporary:
        picture.save(temporary, format="PNG")


def read_png(path, *, depth_scale: float = 1000.0) -> np.ndarray:
    """Read a PNG written by ``write_png`` (or any): 16-bit as depth [m], others as a silhouette (any non-zero)."""
    from PIL import Image

    path = Path(path)
    if not path.is_file():
        raise ConfigurationError(f"image {path} does not exist")
    try:
        picture = Image.open(path)
        array = np.asarray(picture)
    except Exception as error:  # Pillow raises many types for bad files
        raise ConfigurationError(f"cannot read image {path}: {type(error).__name__}: {error}") from None
    if array.dtype in (np.uint16, np.int32) or picture.mode.startswith("I"):
        return array.astype(np.float32) / depth_scale
    if array.ndim == 3:
        array = array[..., :3].max(axis=2)
    return array > 0
