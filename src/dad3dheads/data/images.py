"""Reading a photo as the user sees it: ``(H, W, 3)`` uint8 RGB.

* **EXIF orientation** is applied (``ImageOps.exif_transpose``): a phone photo
  stored sideways with orientation 6 is turned upright, and every coordinate
  ``predict`` reports is in the displayed image.
* **High bit depth** is converted by its range, not clipped: 16-bit grey
  (PIL modes ``I;16``, ``I;16B``, ``I;16L``, ``I``) is divided by 257 so
  that 65535 becomes 255; 32-bit float (``F``) is taken as [0, 1] when its
  values lie there and as 16-bit otherwise. PIL's plain ``convert("RGB")``
  clips such images to white.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["load_rgb"]

_SIXTEEN_BIT = ("I;16", "I;16B", "I;16L", "I;16N", "I")


def load_rgb(path: str | Path) -> np.ndarray:
    """The image at ``path`` as displayed, ``(H, W, 3)`` uint8 RGB; a ``ValueError``
    names the file when it is not an image."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as stored:
            im = ImageOps.exif_transpose(stored)
            if im.mode in _SIXTEEN_BIT or im.mode == "F":
                a = np.asarray(im, dtype=np.float64)
                unit = im.mode == "F" and np.nanmax(a, initial=0.0) <= 1.0
                a = a * 255.0 if unit else a / 257.0
                grey = np.clip(np.nan_to_num(a), 0, 255).round().astype(np.uint8)
                return np.repeat(grey[..., None], 3, axis=2)
            return np.asarray(im.convert("RGB"))
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise ValueError(f"{path}: cannot read as an image ({exc})") from None
