"""The torch ``Dataset`` of DAD-3DHeads-format data, with the published preprocessing
(:mod:`dad3dheads.preprocess`).

Per sample (``docs/conventions.md`` for the frames):

1. the head ``bbox`` is extended on each side by ``0.05 + 0.1 * U(0, 1)`` of
   its width / height when training (fixed at the mean, 0.1, at evaluation),
   clamped to the image and cropped;
2. the crop's longest side is resized to ``S`` (256 by default) and the short
   side zero-padded symmetrically (``geometry.head_crop_transform``); the
   image is warped with exactly that transform (bilinear, corner-origin
   pixels), after an integer box pre-filter when shrinking more than 2x;
3. ImageNet normalisation (``normalize=False`` keeps the crop in [0, 1]).

Targets: model-space GT vertices, GT vertices and the 68 landmarks projected
by the dataset's MV / P and mapped into crop pixels, in-crop flags for the
landmarks, the GT vision-frame rotation,
the camera ``intrinsics`` ``(fx, fy, cx, cy)`` and the ``anchor`` (the image
pixel of the head's rotation centre, for the viewing-ray correction of
:mod:`dad3dheads.geometry.view`), and the crop transform to map predictions
back. The heatmap targets are made per batch, from the landmarks as training
moves them (:func:`batch_heatmaps`, in ``train/datamodule.py``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from ..errors import InputError
from ..geometry.crop import CropTransform
from ..geometry.projection import MESH_OFFSET, model_view_to_vision_rotation, project_to_image
from ..geometry.view import intrinsics_from_projection
from ..headmodel.assets import HeadAssets
from ..preprocess import EVAL_EXTENSION, head_crop, normalize_images
from .format import ATTRIBUTES, Record, read_annotation, read_split, resolve_root
from .images import load_rgb

__all__ = [
    "DAD3DHeadsDataset",
    "batch_heatmaps",
    "crop_transform_from_tensor",
    "crop_transform_to_tensor",
    "in_crop",
]


def batch_heatmaps(points: Tensor, visible: Tensor, size: int, stride: int, sigma: float) -> Tensor:
    """``(*, L, size/stride, size/stride)`` Gaussians at ``points (*, L, 2) / stride``.

    Zero where ``visible`` (``(*, L)``, bool or 0/1) is false; computed in
    ``points``' dtype and device.
    """
    n = size // stride
    c = torch.arange(n, dtype=points.dtype, device=points.device) + 0.5
    px = points[..., 0:1] / stride
    py = points[..., 1:2] / stride
    gx = torch.exp(-((c - px) ** 2) / (2 * sigma**2))
    gy = torch.exp(-((c - py) ** 2) / (2 * sigma**2))
    hm = gy[..., :, None] * gx[..., None, :]
    return hm * visible.to(hm.dtype)[..., None, None]


def in_crop(points: Tensor, size: int) -> Tensor:
    """``(*, 2+)`` points strictly inside the ``size x size`` crop -> bool ``(*,)``."""
    x, y = points[..., 0], points[..., 1]
    return (x > 0) & (x < size) & (y > 0) & (y < size)


class DAD3DHeadsDataset(Dataset):
    """DAD-3DHeads-format samples, preprocessed as the published DAD-3DNet.

    Args:
        root: ``ROOT`` or ``ROOT/DAD-3DHeadsDataset``.
        split: ``train``, ``val`` or ``test`` (test needs annotations to give targets).
        assets: the head model's topology (68 landmarks); its vertex count is
            checked against every annotation.
        image_size: ``S``.
        train: random bbox extension (otherwise fixed at 0.1 per side).
        normalize: ImageNet-normalise ``image`` (otherwise RGB in [0, 1]).
        targets: read the annotations (``False``: images and boxes only, for prediction).

    Images are read by :func:`~dad3dheads.data.images.load_rgb` in their stored
    pixels (no EXIF orientation: the annotations are in those), 16-bit ones by
    their range. An image that cannot be read (missing, truncated, corrupt, too
    large) raises a ``ValueError`` naming the split, the sample's ``item_id`` and
    the file.
        seed: base seed of the random extension (sample ``i`` of epoch ``e``
            uses ``seed + i + e * len``); ``None`` draws from numpy's global RNG.
    """

    def __init__(
        self,
        root: str | Path,
        split: str,
        assets: HeadAssets,
        *,
        image_size: int = 256,
        train: bool = False,
        seed: int | None = 0,
        normalize: bool = True,
        targets: bool = True,
    ) -> None:
        self.dataset_dir = resolve_root(root)
        self.split = split
        self.records: list[Record] = read_split(self.dataset_dir, split)
        self.assets = assets
        self.image_size = image_size
        self.train = train
        self.seed = seed
        self.epoch = 0
        self.normalize = normalize
        self.targets = targets

    def __len__(self) -> int:
        return len(self.records)

    def set_epoch(self, epoch: int) -> None:
        """The epoch whose random boxes ``train`` samples get (with a ``seed``: sample ``i``
        of epoch ``e`` is the same for the same seed, and another box the next epoch)."""
        self.epoch = epoch

    def _extension(self, index: int) -> tuple[float, float, float, float]:
        if not self.train:
            return (EVAL_EXTENSION,) * 4
        if self.seed is None:
            u = np.random.uniform(size=4)
        else:
            u = np.random.default_rng(self.seed + index + self.epoch * len(self)).uniform(size=4)
        return tuple(float(v) for v in 0.05 + 0.1 * u)  # type: ignore[return-value]

    def __getitem__(self, index: int) -> dict[str, Any]:
        rec = self.records[index]
        img_path = self.dataset_dir / rec.img_path
        try:
            # the stored pixels (annotations are in them: no EXIF orientation); 16-bit by range
            image = load_rgb(img_path, exif_orientation=False)
        except ValueError as exc:  # names the file; add the sample
            raise InputError(f"{self.split} sample {rec.item_id!r}: {exc}") from None
        H, W = image.shape[:2]
        pixels, transform = head_crop(image, rec.bbox, self.image_size, self._extension(index))
        crop = torch.from_numpy(pixels.transpose(2, 0, 1))
        out: dict[str, Any] = {
            "item_id": rec.item_id,
            "image": normalize_images(crop) if self.normalize else crop.contiguous(),
            "crop": crop_transform_to_tensor(transform),
            "bbox": torch.tensor(rec.bbox, dtype=torch.float64),
            "image_height": H,
            "image_size": torch.tensor([W, H], dtype=torch.float64),
            "attributes": {k: str((rec.attributes or {}).get(k, "")).lower() for k in ATTRIBUTES},
        }
        if rec.annotation_path is None or not self.targets:
            return out
        ann = read_annotation(self.dataset_dir / rec.annotation_path, self.assets.num_vertices)
        v = torch.from_numpy(ann.vertices)
        mv = torch.from_numpy(ann.model_view)
        P = torch.from_numpy(ann.projection)
        px, _ = project_to_image(v, mv, P, float(H))
        lmk3d = self.assets.landmarks68(v[None])[0]
        lmk_px, _ = project_to_image(lmk3d, mv, P, float(H))
        anchor_model = -torch.tensor([MESH_OFFSET], dtype=v.dtype)
        anchor, _ = project_to_image(anchor_model, mv, P, float(H))
        v_crop = transform.apply(px)
        l_crop = transform.apply(lmk_px)
        visible = in_crop(l_crop, self.image_size)
        out.update(
            vertices=v.float(),
            vertices_crop=v_crop.float(),
            landmarks_crop=l_crop.float(),
            landmarks_visible=visible,
            rotation=model_view_to_vision_rotation(mv).float(),
            model_view=mv.float(),
            projection=P.float(),
            anchor=anchor[0, :2].double(),
            intrinsics=intrinsics_from_projection(P, float(H)).double(),
        )
        return out


def crop_transform_to_tensor(transform: CropTransform) -> torch.Tensor:
    """``(5,)`` float64 ``[origin_x, origin_y, scale, pad_x, pad_y]``: a sample's ``crop``."""
    return torch.tensor([*transform.origin, transform.scale, *transform.pad], dtype=torch.float64)


def crop_transform_from_tensor(crop: torch.Tensor) -> CropTransform:
    """Rebuild the :class:`CropTransform` stored in a sample's ``crop`` (5,) tensor."""
    ox, oy, s, px, py = (float(x) for x in crop)
    return CropTransform(origin=(ox, oy), scale=s, pad=(px, py))
