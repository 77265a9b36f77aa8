"""Reading a photo as the user sees it: ``(H, W, 3)`` uint8 RGB.

* **EXIF orientation** is applied (as ``ImageOps.exif_transpose`` does): a
  phone photo stored sideways with orientation 6 is turned upright, and every
  coordinate ``predict`` reports is in the displayed image. A dataset's
  annotations are in the stored pixels: its readers pass
  ``exif_orientation=False``.
* **High bit depth** is converted by its range, not clipped: 16-bit grey
  (PIL modes ``I;16``, ``I;16B``, ``I;16L``, ``I``) is divided by 257 so
  that 65535 becomes 255; 32-bit float (``F``) is taken as [0, 1] when its
  values lie there and as 16-bit otherwise. PIL's plain ``convert("RGB")``
  clips such images to white.
* **Size** is bounded: an image of more than :data:`MAX_PIXELS` pixels is
  refused from its header, before anything is decoded, and so is one that PIL
  itself refuses as a decompression bomb (``DecompressionBombError``, above
  ``2 * PIL.Image.MAX_IMAGE_PIXELS``). Below the limit PIL's
  ``DecompressionBombWarning`` is not shown: the limit is this one.
* **Memory**: the decoded image is copied into the result strip by strip
  (orientation and 16-bit conversion included), so reading holds PIL's decoded
  image plus the result and no further full-size copy: about 7 bytes per pixel
  at the peak for an 8-bit RGB photo (1 GB for 144 MP), 3 after.

Every refusal (not an image, truncated or corrupt, unreadable, too large, out
of memory) is a ``ValueError`` whose message starts with the file's path and
says why, so that a batch can report the file and go on.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from PIL import Image

__all__ = ["MAX_PIXELS", "load_rgb"]

#: The most pixels :func:`load_rgb` decodes: 178,956,970 (about 179 MP, e.g.
#: 13,377 x 13,377 or a 150 MP medium-format photo), PIL's own default threshold
#: for refusing an image as a decompression bomb, applied whatever PIL's setting.
#: Such an image is 0.54 GB as uint8 RGB, about 1.3 GB at the peak of reading it.
MAX_PIXELS = 178_956_970

_SIXTEEN_BIT = ("I;16", "I;16B", "I;16L", "I;16N", "I")
_STRIP_BYTES = 1 << 24  # the decoded image is copied out in strips of about this size
_ORIENTATION_TAG = 0x0112
# what opening or decoding a bad file raises: UnidentifiedImageError and a truncated
# file's "image file is truncated" are OSErrors, DecompressionBombError a plain
# Exception, and a corrupt file can make a PIL plugin raise SyntaxError, EOFError,
# struct.error, IndexError, ...: all of them refuse that one file
_PIL_ERRORS = (Exception, MemoryError)


def _stored_view(out: np.ndarray, orientation: int) -> np.ndarray:
    """A view of the displayed image ``out`` indexed like the stored image: writing the
    stored pixels into it fills ``out`` as ``ImageOps.exif_transpose`` would (EXIF
    orientations 2 to 8; anything else is upright)."""
    if orientation == 2:  # FLIP_LEFT_RIGHT
        return out[:, ::-1]
    if orientation == 3:  # ROTATE_180
        return out[::-1, ::-1]
    if orientation == 4:  # FLIP_TOP_BOTTOM
        return out[::-1]
    if orientation == 5:  # TRANSPOSE
        return out.transpose(1, 0, 2)
    if orientation == 6:  # ROTATE_270: displayed = stored turned 90 deg clockwise
        return np.rot90(out, 1)
    if orientation == 7:  # TRANSVERSE
        return out[::-1, ::-1].transpose(1, 0, 2)
    if orientation == 8:  # ROTATE_90: displayed = stored turned 90 deg counter-clockwise
        return np.rot90(out, -1)
    return out


def _displayed_shape(width: int, height: int, orientation: int) -> tuple[int, int, int]:
    turned = orientation in (5, 6, 7, 8)
    return (width, height, 3) if turned else (height, width, 3)


def _decode(im: Image.Image, exif_orientation: bool) -> np.ndarray:
    """The loaded PIL image ``im`` as ``(H, W, 3)`` uint8 RGB, copied out in strips."""
    width, height = im.size
    orientation = 1
    if exif_orientation:
        value = im.getexif().get(_ORIENTATION_TAG, 1)
        orientation = value if isinstance(value, int) else 1
    out = np.empty(_displayed_shape(width, height, orientation), np.uint8)
    stored = _stored_view(out, orientation)
    rows = max(1, _STRIP_BYTES // max(1, 4 * width))
    if im.mode in _SIXTEEN_BIT or im.mode == "F":
        unit = False
        if im.mode == "F":  # [0, 1] or 16-bit, by the largest value of the whole image
            peak = 0.0
            for y in range(0, height, rows):
                values = np.asarray(im.crop((0, y, width, min(y + rows, height))))
                peak = max(peak, float(np.nanmax(values, initial=0.0)))
            unit = peak <= 1.0
        for y in range(0, height, rows):
            y1 = min(y + rows, height)
            a = np.asarray(im.crop((0, y, width, y1)), dtype=np.float64)
            a = a * 255.0 if unit else a / 257.0
            grey = np.clip(np.nan_to_num(a), 0, 255).round().astype(np.uint8)
            stored[y:y1] = grey[..., None]
        return out
    for y in range(0, height, rows):
        y1 = min(y + rows, height)
        strip = im.crop((0, y, width, y1))
        stored[y:y1] = np.asarray(strip if strip.mode == "RGB" else strip.convert("RGB"))
    return out


def _refusal(path: Path, exc: BaseException) -> InputError:
    """The ``InputError`` for a file PIL could not open or decode."""
    from PIL import Image

    if isinstance(exc, Image.DecompressionBombError):
        return InputError(f"{path}: refused as a possible decompression bomb ({exc})")
    if isinstance(exc, MemoryError):
        return InputError(f"{path}: not enough memory to decode the image")
    return InputError(f"{path}: cannot read as an image ({exc})")


def load_rgb(
    path: str | Path, *, exif_orientation: bool = True, max_pixels: int | None = None
) -> np.ndarray:
    """The image at ``path`` as ``(H, W, 3)`` uint8 RGB, 16-bit and float images converted
    by their range.

    Args:
        path: the image file.
        exif_orientation: apply the EXIF orientation (the photo as displayed;
            default). ``False``: the stored pixels, the frame a dataset's
            annotations are in.
        max_pixels: refuse an image with more pixels (default :data:`MAX_PIXELS`).

    Raises:
        ValueError: the file is not a readable image (missing, not an image,
            truncated or corrupt, a decompression bomb), has more than
            ``max_pixels`` pixels, or does not fit in memory; the message starts
            with ``path`` and says why.
    """
    from PIL import Image

    path = Path(path)
    limit = MAX_PIXELS if max_pixels is None else int(max_pixels)
    with warnings.catch_warnings():  # the limit below is the one that applies
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            stored = Image.open(path)
        except _PIL_ERRORS as exc:
            raise _refusal(path, exc) from None
        with stored:
            width, height = stored.size
            if width * height > limit:
                raise InputError(
                    f"{path}: {width} x {height} = {width * height:,} pixels, more than the "
                    f"{limit:,} an image may have (dad3dheads.data.images.MAX_PIXELS); not read"
                )
            try:
                stored.load()
                return _decode(stored, exif_orientation)
            except _PIL_ERRORS as exc:
                raise _refusal(path, exc) from None
