"""Crop, resize and pad transforms between image pixels and crop pixels.

Pixel coordinates are continuous with the origin at the top-left CORNER of the
image, x right, y down: pixel column ``i``, row ``j`` covers
``[i, i + 1) x [j, j + 1)`` and its centre is ``(i + 0.5, j + 0.5)``. In this
convention resizing by a factor ``s`` is exactly ``p -> s * p`` (see
``docs/conventions.md``, "Crop pixels").

A :class:`CropTransform` is the axis-aligned map ``p' = (p - origin) * scale + pad``
from original-image pixels to crop pixels; it is closed under composition and
has an exact inverse. A :class:`CropBatch` is a batch of them as tensors (what a
batch of crops carries through the network, training and inference); its packed
``(B, 5)`` form ``[origin_x, origin_y, scale, pad_x, pad_y]`` is a dataset sample's
``crop`` as the DataLoader collates it (:meth:`CropBatch.from_packed`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from ..errors import InputError

__all__ = ["CropBatch", "CropBox", "CropTransform", "extend_bbox", "head_crop_transform"]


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


@dataclass(frozen=True, eq=False)
class CropBatch:
    """``B`` crop transforms ``p_crop = (p_image - origin) * scale + pad``, as tensors.

    The batched :class:`CropTransform` (without ``out_size``: every crop of a batch
    has the network's input size). Functions that take a batch of crops take one
    of these; where the packed ``(B, 5)`` tensor of a dataset batch (its ``"crop"``
    key) comes in, it is converted once with :meth:`from_packed` (or :meth:`of`).

    Attributes:
        origin: ``(B, 2)`` the image pixel ``(ox, oy)`` that maps to ``pad``.
        scale: ``(B,)`` the resize factors.
        pad: ``(B, 2)`` the padding ``(px, py)`` on the left / top, crop pixels.
    """

    origin: Tensor
    scale: Tensor
    pad: Tensor

    @classmethod
    def from_packed(cls, crop: Tensor) -> CropBatch:
        """From the packed ``(B, 5)`` ``[origin_x, origin_y, scale, pad_x, pad_y]`` (views
        of ``crop``, which is not copied)."""
        if crop.dim() != 2 or crop.shape[1] != 5:
            raise InputError(f"a packed crop batch is (B, 5), got {tuple(crop.shape)}")
        return cls(origin=crop[:, 0:2], scale=crop[:, 2], pad=crop[:, 3:5])

    @classmethod
    def of(cls, crop: CropBatch | Tensor) -> CropBatch:
        """``crop`` itself, or the :meth:`from_packed` of a packed ``(B, 5)`` tensor."""
        return crop if isinstance(crop, CropBatch) else cls.from_packed(crop)

    @classmethod
    def stack(cls, transforms: Sequence[CropTransform]) -> CropBatch:
        """The float64 batch of single :class:`CropTransform` s."""
        return cls.from_packed(
            torch.tensor(
                [[*t.origin, t.scale, *t.pad] for t in transforms], dtype=torch.float64
            ).reshape(len(transforms), 5)
        )

    def packed(self) -> Tensor:
        """The packed ``(B, 5)`` ``[origin_x, origin_y, scale, pad_x, pad_y]``."""
        return torch.cat([self.origin, self.scale[:, None], self.pad], dim=1)

    def __len__(self) -> int:
        return int(self.scale.shape[0])

    def __getitem__(self, b: int) -> CropTransform:
        """Crop ``b`` as a :class:`CropTransform` (float values, ``out_size`` unset)."""
        ox, oy = (float(v) for v in self.origin[b])
        px, py = (float(v) for v in self.pad[b])
        return CropTransform(origin=(ox, oy), scale=float(self.scale[b]), pad=(px, py))

    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> CropBatch:
        """The batch on ``device`` and / or in ``dtype``."""
        return CropBatch(
            origin=self.origin.to(device=device, dtype=dtype),
            scale=self.scale.to(device=device, dtype=dtype),
            pad=self.pad.to(device=device, dtype=dtype),
        )

    def _terms(self, points: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """origin, scale and pad broadcast over ``(B, N, D)`` points, in their dtype."""
        c = self.to(points.device, points.dtype)
        return c.origin[:, None], c.scale[:, None, None], c.pad[:, None]

    def apply(self, points: Tensor) -> Tensor:
        """Image pixels ``(B, N, 2)`` (or ``(B, N, 3)``: z is scaled too) to crop pixels,
        computed in the points' dtype (as :meth:`CropTransform.apply`)."""
        o, s, p = self._terms(points)
        out = points.clone()
        out[..., :2] = (points[..., :2] - o) * s + p
        if points.shape[-1] == 3:
            out[..., 2] = points[..., 2] * s[..., 0]
        return out

    def invert(self, points: Tensor) -> Tensor:
        """Crop pixels ``(B, N, 2|3)`` back to image pixels (the exact inverse of
        :meth:`apply`)."""
        o, s, p = self._terms(points)
        out = points.clone()
        out[..., :2] = (points[..., :2] - p) / s + o
        if points.shape[-1] == 3:
            out[..., 2] = points[..., 2] / s[..., 0]
        return out

    def mirrored(self, width: Tensor, size: float) -> CropBatch:
        """The crops of the left/right mirrored images (``X' = W - X`` in image pixels,
        ``x' = S - x`` in crop pixels: ``S - x = (X' - (W - ox)) k + (S - px)``), for
        image widths ``width`` ``(B,)`` and ``size``-pixel crops."""
        ox = (width - self.origin[:, 0]).to(self.origin.dtype)
        px = (size - self.pad[:, 0]).to(self.pad.dtype)
        return CropBatch(
            origin=torch.stack([ox, self.origin[:, 1]], dim=1),
            scale=self.scale,
            pad=torch.stack([px, self.pad[:, 1]], dim=1),
        )

    def then_zoom(self, zoom: Tensor, shift: Tensor, size: float) -> CropBatch:
        """Followed by the crop-pixel map ``q = zoom (p - S/2) + S/2 + shift`` (``zoom``
        ``(B,)``, ``shift`` ``(B, 2)``, ``size``-pixel crops): scale ``k zoom``, pad
        ``pad zoom + (1 - zoom) S / 2 + shift``."""
        z, t = zoom.to(self.scale.dtype), shift.to(self.pad.dtype)
        half = size / 2
        return CropBatch(
            origin=self.origin,
            scale=self.scale * z,
            pad=self.pad * z[:, None] + (1 - z[:, None]) * half + t,
        )

    def resized(self, factor: float) -> CropBatch:
        """For the crops resampled by ``factor`` (crop pixels ``q = factor p``)."""
        return CropBatch(origin=self.origin, scale=self.scale * factor, pad=self.pad * factor)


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
