"""The network's input: a head box cropped, resized and padded, then ImageNet-normalised.

The published DAD-3DNet preprocessing, in one place for every user (the torch
``Dataset``, 2D-landmark samples, prediction, test-time augmentation, the ONNX
contract, training's augmentation):

1. the head box is extended on each side (by :data:`EVAL_EXTENSION` of its width /
   height at evaluation; training draws ``0.05 + 0.1 * U(0, 1)`` per side) and clamped
   to the image (:func:`~dad3dheads.geometry.crop.extend_bbox`);
2. its longest side is resized to ``S`` and the short side zero-padded symmetrically
   (:func:`~dad3dheads.geometry.crop.head_crop_transform`);
3. the image is warped with exactly that transform (:func:`crop_image`);
4. ImageNet normalisation (:func:`normalize_images`).

:func:`head_crop` is steps 1 to 3. Layer 2 (``docs/architecture.md``): the dataset
code of layer 3 crops as inference does, so this sits below both.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from .geometry.crop import CropTransform, extend_bbox, head_crop_transform

__all__ = [
    "EVAL_EXTENSION",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "crop_image",
    "head_crop",
    "normalize_images",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
#: the head box's extension per side at evaluation: the mean of ``0.05 + 0.1 * U(0, 1)``
EVAL_EXTENSION = 0.1


def head_crop(
    image: np.ndarray,
    head_box: tuple[float, float, float, float],
    size: int,
    extension: tuple[float, float, float, float] = (EVAL_EXTENSION,) * 4,
) -> tuple[np.ndarray, CropTransform]:
    """The ``size x size`` network crop of ``head_box`` (``[x, y, w, h]`` image pixels)
    in ``(H, W, 3)`` uint8 ``image``: float32 ``(size, size, 3)`` in [0, 1] and its
    image-to-crop transform. ``extension``: ``(left, top, right, bottom)`` fractions of
    the box's width / height added before clamping to the image."""
    H, W = image.shape[:2]
    box = extend_bbox(head_box, extension, (W, H))
    transform = head_crop_transform(box, size)
    return crop_image(image, transform, size), transform


def crop_image(image: np.ndarray, transform: CropTransform, size: int) -> np.ndarray:
    """Warp ``(H, W, 3)`` uint8 into the ``size x size`` crop of ``transform`` (float32 0..1).

    Output pixel centre ``(i + 0.5, j + 0.5)`` samples the input at
    ``transform.invert(...)`` with bilinear interpolation (input pixel centres
    at ``k + 0.5``); outside the image is zero.
    """
    scale = transform.scale
    origin = np.array(transform.origin, np.float64)
    factor = int(np.floor(1.0 / scale)) if scale < 0.5 else 1
    # only the part of the image the crop samples (plus 2 pooled pixels for the
    # bilinear taps), cut on the pooling grid so the result is unchanged
    H0, W0 = image.shape[:2]
    lo = origin - np.array(transform.pad) / scale
    hi = lo + size / scale
    margin = 2 * factor
    x0 = max(int(np.floor(lo[0])) - margin, 0) // factor * factor
    y0 = max(int(np.floor(lo[1])) - margin, 0) // factor * factor
    x1 = min(int(np.ceil(hi[0])) + margin, W0)
    y1 = min(int(np.ceil(hi[1])) + margin, H0)
    if x1 <= x0 or y1 <= y0:  # the crop lies outside the image
        return np.zeros((size, size, 3), np.float32)
    if x1 < W0:  # keep the pooling grid's right / bottom edges where the full image has them
        x1 = x0 + (x1 - x0 + factor - 1) // factor * factor
    if y1 < H0:
        y1 = y0 + (y1 - y0 + factor - 1) // factor * factor
    x1, y1 = min(x1, W0), min(y1, H0)
    part = np.asarray(image)[y0:y1, x0:x1]
    origin = origin - np.array([x0, y0], np.float64)
    img = torch.from_numpy(np.array(part, dtype=np.float32)).permute(2, 0, 1)[None] / 255.0
    if factor > 1:  # box pre-filter: p -> p / factor exactly in corner-origin pixels
        H, W = img.shape[-2:]
        img = torch.nn.functional.avg_pool2d(
            img[..., : H - H % factor, : W - W % factor], factor, factor
        )
        scale, origin = scale * factor, origin / factor
    H, W = img.shape[-2:]
    centres = torch.arange(size, dtype=torch.float64) + 0.5
    xs = (centres - transform.pad[0]) / scale + origin[0]
    ys = (centres - transform.pad[1]) / scale + origin[1]
    gx = (2.0 * xs / W - 1.0).float()
    gy = (2.0 * ys / H - 1.0).float()
    grid = torch.stack(torch.meshgrid(gy, gx, indexing="ij")[::-1], dim=-1)[None]
    out = torch.nn.functional.grid_sample(
        img, grid, mode="bilinear", padding_mode="zeros", align_corners=False
    )
    return out[0].permute(1, 2, 0).numpy()


def normalize_images(images: Tensor) -> Tensor:
    """``(*, 3, H, W)`` images in [0, 1] -> ImageNet-normalised (same dtype and device)."""
    mean = torch.tensor(IMAGENET_MEAN, dtype=images.dtype, device=images.device)[:, None, None]
    std = torch.tensor(IMAGENET_STD, dtype=images.dtype, device=images.device)[:, None, None]
    return (images - mean) / std
