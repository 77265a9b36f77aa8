"""Crop, resize and pad transforms between image pixels and crop pixels.

Pixel coordinates are continuous with the origin at the top-left CORNER of the
image, x right, y down: pixel column ``i``, row ``j`` covers
``[i, i + 1) x [j, j + 1)`` and its centre is ``(i + 0.5, j + 0.5)``. In this
convention resizing by a factor ``s`` is exactly ``p -> s * p`` (see
``docs/conventions.md``, "Crop pixels").

A :class:`CropTransform` is the axis-aligned map ``p' = (p - origin) * scale + pad``
from original-image pixels to crop pixels; it is closed under composition and
has an exact inverse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from ..errors import InputError

__all__ = ["CropBox", "CropTransform", "extend_bbox", "head_crop_transform"]


@dataclass(frozen=True)
class CropBox:
    """An integer pixel box ``[x0, x1) x [y0, y1)`` in an image."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0


@dataclass(frozen=True)
class CropTransform:
    """``p_crop = (p_image - origin) * scale + pad``, for x and y alike.

    Attributes:
        origin: ``(ox, oy)`` image pixel that maps to the crop's ``pad``.
        scale: the resize factor (same for x and y).
        pad: ``(px, py)`` padding added on the left / top, in crop pixels.
        out_size: ``(width, height)`` of the crop in pixels.
    """

    origin: tuple[float, float]
    scale: float
    pad: tuple[float, float] = (0.0, 0.0)
    out_size: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        if not (self.scale > 0 and math.isfinite(self.scale)):
            raise InputError(f"scale must be a positive finite number, got {self.scale}")

    def matrix(self, dtype: torch.dtype = torch.float64) -> Tensor:
        """The 3x3 affine matrix acting on homogeneous column vectors ``[x, y, 1]``."""
        s = self.scale
        return torch.tensor(
            [
                [s, 0.0, self.pad[0] - s * self.origin[0]],
                [0.0, s, self.pad[1] - s * self.origin[1]],
                [0.0, 0.0, 1.0],
            ],
            dtype=dtype,
        )

    def apply(self, points: Tensor) -> Tensor:
        """Image pixels ``(*, 2)`` (or ``(*, 3)``: z is scaled too) to crop pixels."""
        out = points.clone()
        out[..., 0] = (points[..., 0] - self.origin[0]) * self.scale + self.pad[0]
        out[..., 1] = (points[..., 1] - self.origin[1]) * self.scale + self.pad[1]
        if points.shape[-1] == 3:
            out[..., 2] = points[..., 2] * self.scale
        return out

    def invert(self, points: Tensor) -> Tensor:
        """Crop pixels back to image pixels (the exact inverse of :meth:`apply`)."""
        out = points.clone()
        out[..., 0] = (points[..., 0] - self.pad[0]) / self.scale + self.origin[0]
        out[..., 1] = (points[..., 1] - self.pad[1]) / self.scale + self.origin[1]
        if points.shape[-1] == 3:
            out[..., 2] = points[..., 2] / self.scale
        return out

    def inverse(self) -> CropTransform:
        """The inverse transform (crop pixels to image pixels) as a CropTransform."""
        return CropTransform(
            origin=self.pad,
            scale=1.0 / self.scale,
            pad=self.origin,
            out_size=(0, 0),
        )

    def then(self, other: CropTransform) -> CropTransform:
        """Composition: first ``self``, then ``other``."""
        # other((p - o1) s1 + p1) = (p - o1) s1 s2 + (p1 - o2) s2 + p2
        s = self.scale * other.scale
        pad = (
            (self.pad[0] - other.origin[0]) * other.scale + other.pad[0],
            (self.pad[1] - other.origin[1]) * other.scale + other.pad[1],
        )
        return CropTransform(origin=self.origin, scale=s, pad=pad, out_size=other.out_size)


def extend_bbox(
    bbox_xywh: tuple[float, float, float, float],
    fractions: tuple[float, float, float, float],
    image_size: tuple[int, int],
) -> CropBox:
    """Extend a head box on each side and clamp it to the image.

    Args:
        bbox_xywh: ``[x, y, w, h]`` in image pixels (the dataset's ``bbox``).
        fractions: ``(left, top, right, bottom)`` extensions, as fractions of
            ``w`` (left/right) and ``h`` (top/bottom). The published
            preprocessing uses ``0.05 + 0.1 * U(0, 1)`` per side when training.
        image_size: ``(width, height)`` of the image.

    Returns:
        The integer :class:`CropBox`, clamped to the image, non-empty.
    """
    x, y, w, h = (float(v) for v in bbox_xywh)
    if not all(math.isfinite(v) for v in (x, y, w, h)) or w <= 0 or h <= 0:
        raise InputError(f"bbox must be finite [x, y, w, h] with w, h > 0, got {bbox_xywh}")
    W, H = image_size
    left, top, right, bottom = fractions
    x0 = max(0, math.floor(x - left * w))
    y0 = max(0, math.floor(y - top * h))
    x1 = min(W, math.ceil(x + w + right * w))
    y1 = min(H, math.ceil(y + h + bottom * h))
    if x1 <= x0 or y1 <= y0:
        raise InputError(f"bbox {bbox_xywh} does not overlap the {W}x{H} image")
    return CropBox(x0, y0, x1, y1)


def head_crop_transform(box: CropBox, out_size: int) -> CropTransform:
    """Crop ``box``, resize its longest side to ``out_size``, centre-pad to a square.

    This is the published DAD-3DNet preprocessing. The padding is split as
    ``floor(extra / 2)`` before and the rest after, in crop pixels.

    Args:
        box: the crop box in image pixels.
        out_size: side of the square network input.

    Returns:
        The image-to-crop :class:`CropTransform`.
    """
    if out_size <= 0:
        raise InputError(f"out_size must be positive, got {out_size}")
    longest = max(box.width, box.height)
    scale = out_size / longest
    new_w = round(box.width * scale)
    new_h = round(box.height * scale)
    pad_x = (out_size - new_w) // 2
    pad_y = (out_size - new_h) // 2
    return CropTransform(
        origin=(float(box.x0), float(box.y0)),
        scale=scale,
        pad=(float(pad_x), float(pad_y)),
        out_size=(out_size, out_size),
    )
