"""Whole-batch augmentation of training batches, in both pipelines (``data.cache`` true
or false: :meth:`~dad3dheads.train.datamodule.DAD3DDataModule.on_after_batch_transfer`).

A training batch is augmented as a whole, on the device it is on:
:func:`augment_batch` zooms and shifts the crops and jitters their colour, moving
every crop-pixel target and the crop transform exactly with the image;
:func:`flip_batch` mirrors a share of the samples left/right with all their
targets (``data.real_flip``: the 2D-only samples);
:func:`normalize_batch` turns the images (0..255) into the network's input.
Heatmaps and visibility are made afterwards, from the moved landmarks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from ..errors import InputError
from ..geometry.crop import CropBatch
from ..preprocess import normalize_images

__all__ = ["augment_batch", "flip_batch", "normalize_batch"]


def normalize_batch(image_u8: Tensor) -> Tensor:
    """``(B, 3, S, S)`` in 0..255 (uint8 or float) -> ImageNet-normalised float
    (channels-last memory)."""
    x = normalize_images(image_u8.float() / 255.0)
    return x.contiguous(memory_format=torch.channels_last)


#: diag(-1, 1, 1, 1): mirrors x of homogeneous points (model space, or either camera's)
_MIRROR4 = (-1.0, 1.0, 1.0, 1.0)


def flip_batch(
    batch: dict[str, Any],
    size: int,
    maps: tuple[Tensor, Tensor],
    p: float = 0.5,
    generator: torch.Generator | None = None,
    eligible: Tensor | None = None,
) -> dict[str, Any]:
    """Mirror a random share ``p`` of the samples (of those ``eligible`` ``(B,)`` marks,
    when given) left/right, with all their targets.

    A mirrored sample is the mirror image of its whole scene about the image's
    vertical centre line (``X' = W - X`` in image pixels, ``x' = S - x`` in
    crop pixels), so it is another valid sample of the same camera model: the
    head becomes its mirror image (model-space vertices ``v' = M v[map]`` with
    ``M = diag(-1, 1, 1)``, the points renumbered by the head model's
    left/right ``maps``, vertices and 68 landmarks, from
    :func:`~dad3dheads.headmodel.symmetry.mirror_maps`), the rotation becomes
    ``M R M``, the model-view matrix ``M4 MV M4`` (``M4 = diag(-1, 1, 1, 1)``), the
    projection (to pixels) ``A P M4`` with ``A`` taking ``X`` to ``W - X``, the
    principal point, anchor and box mirror in x and the crop transform maps
    ``X'`` onto ``S - x``. Keys that a batch lacks are left out; visibility and
    heatmaps must be made after this, from the mirrored landmarks. A new dict
    is returned; the input's tensors are not changed.
    """
    if not 0.0 <= p <= 1.0:
        raise InputError(f"the flip probability must be in [0, 1], got {p}")
    img = batch["image"]
    B, dev = img.shape[0], img.device
    chosen = torch.rand(B, generator=generator) < p
    if eligible is not None:
        chosen &= eligible.detach().cpu().bool()
    pick = chosen.nonzero()[:, 0].to(dev)
    out = dict(batch)
    if len(pick) == 0:
        return out
    vmap, lmap = (m.to(dev) for m in maps)
    needs_width = [k for k in ("crop", "bbox", "anchor", "intrinsics", "projection") if k in batch]
    if needs_width and "image_size" not in batch:
        raise KeyError(f"flip_batch: mirroring {needs_width} needs the batch's image_size")
    mirror = _Mirroring(batch, out, pick, dev)
    mirror.put("image", img[pick].flip(-1))
    _mirror_head(mirror, size, vmap, lmap)
    _mirror_camera(mirror, size)
    return out


@dataclass(frozen=True)
class _Mirroring:
    """One :func:`flip_batch` call: the input ``batch``, the new batch ``out`` that
    receives the mirrored values, the indices ``pick`` of the mirrored samples and the
    batch's device ``dev``."""

    batch: dict[str, Any]
    out: dict[str, Any]
    pick: Tensor
    dev: torch.device

    def width(self) -> Tensor:
        """W of the chosen samples (only asked for when the batch has ``image_size``)."""
        return self.batch["image_size"][self.pick, 0]

    def put(self, key: str, value: Tensor) -> None:
        """``out[key]``: a copy of the batch's tensor with the chosen samples' rows
        replaced by ``value`` (in the tensor's dtype)."""
        full = self.batch[key].clone()
        full[self.pick] = value.to(full.dtype)
        self.out[key] = full

    def conjugate(self, key: str, diagonal: tuple[float, ...]) -> Tensor:
        """``D A D`` of the chosen samples' matrices ``A``, ``D = diag(diagonal)``."""
        d = torch.tensor(diagonal, dtype=self.batch[key].dtype, device=self.dev)
        return self.batch[key][self.pick] * d[:, None] * d[None, :]

    def mirror_column(self, key: str, column: int) -> Tensor:
        """The chosen samples' rows of ``key`` with ``column`` (image pixels) mirrored:
        ``X -> W - X``."""
        v = self.batch[key][self.pick].clone()
        v[:, column] = self.width() - v[:, column]
        return v


def _mirror_head(mirror: _Mirroring, size: int, vmap: Tensor, lmap: Tensor) -> None:
    """The head's targets mirrored: model-space vertices ``M v[vmap]``, crop-pixel points
    renumbered and ``x -> size - x``, the landmark weights renumbered, the rotation
    ``M R M`` and the model-view matrix ``M4 MV M4``."""
    batch, pick, dev = mirror.batch, mirror.pick, mirror.dev
    if "vertices" in batch:
        mirror.put(
            "vertices", batch["vertices"][pick][:, vmap] * torch.tensor([-1.0, 1.0, 1.0]).to(dev)
        )
    for key, m in (("vertices_crop", vmap), ("landmarks_crop", lmap)):
        if key in batch:
            pts = batch[key][pick][:, m].clone()
            pts[..., 0] = size - pts[..., 0]
            mirror.put(key, pts)
    if "point_weight" in batch:
        mirror.put("point_weight", batch["point_weight"][pick][:, lmap])
    if "rotation" in batch:
        mirror.put("rotation", mirror.conjugate("rotation", _MIRROR4[:3]))
    if "yaw" in batch:  # a yaw label alone: the mirror image turns the other way
        mirror.put("yaw", -batch["yaw"][pick])
    if "model_view" in batch:
        mirror.put("model_view", mirror.conjugate("model_view", _MIRROR4))


def _mirror_camera(mirror: _Mirroring, size: int) -> None:
    """The camera's and the crop's targets mirrored about the image's vertical centre
    line: the projection ``A P M4``, the crop transform, the box, the anchor and the
    principal point."""
    batch, pick, dev = mirror.batch, mirror.pick, mirror.dev
    if "projection" in batch:  # pixels x = c0 / c3: P' = A P M4, A: c0 -> W c3 - c0
        P = batch["projection"][pick]
        M = torch.tensor(_MIRROR4, dtype=P.dtype, device=dev)
        A = torch.diag(M).expand(len(pick), 4, 4).clone()
        A[:, 0, 3] = mirror.width().to(P.dtype)
        mirror.put("projection", A @ (P * M[None, :]))
    if "crop" in batch:  # x = (X - ox) k + px  ->  S - x = (X' - (W - ox)) k + (S - px)
        crop = CropBatch.from_packed(batch["crop"][pick])
        mirror.put("crop", crop.mirrored(mirror.width(), size).packed())
    if "bbox" in batch:  # x, y, w, h: the left edge is W - (x + w)
        box = mirror.mirror_column("bbox", 0)
        box[:, 0] -= box[:, 2]
        mirror.put("bbox", box)
    if "anchor" in batch:
        mirror.put("anchor", mirror.mirror_column("anchor", 0))
    if "intrinsics" in batch:  # fx, fy, cx, cy
        mirror.put("intrinsics", mirror.mirror_column("intrinsics", 2))


def augment_batch(
    batch: dict[str, Any],
    size: int,
    *,
    zoom: float = 0.1,
    shift: float = 0.05,
    color: float = 0.2,
    generator: torch.Generator | None = None,
) -> dict[str, Any]:
    """Zoom ``1 +- zoom`` about the centre, shift ``+- shift * size``, jitter colour (in place).

    Crop pixels move as ``q = s (p - S/2) + S/2 + t``; the crop transform's
    scale becomes ``k s`` and its pad ``pad s + (1 - s) S / 2 + t``, so
    mapping predictions back to the image stays exact.
    """
    img = batch["image"]
    B = img.shape[0]
    dev = img.device

    def u(*shape: int) -> Tensor:
        return torch.rand(*shape, generator=generator).to(dev) * 2 - 1

    s = 1 + zoom * u(B)
    t = shift * size * u(B, 2)
    theta = torch.zeros(B, 2, 3, device=dev)
    theta[:, 0, 0] = theta[:, 1, 1] = 1 / s
    theta[:, :, 2] = -2 * t / (size * s[:, None])
    grid = torch.nn.functional.affine_grid(theta, [B, 3, size, size], align_corners=False)
    x = torch.nn.functional.grid_sample(
        img.float(), grid, mode="bilinear", padding_mode="zeros", align_corners=False
    )
    gain = 1 + color * u(B)[:, None, None, None]
    bias = 0.5 * color * 255 * u(B)[:, None, None, None]
    batch["image"] = (x * gain + bias).clamp(0, 255)
    half = size / 2

    def move(p: Tensor) -> Tensor:
        out = p.clone()
        sp = s.to(p.dtype).view(B, *([1] * (p.dim() - 2)), 1)
        tp = t.to(p.dtype).view(B, *([1] * (p.dim() - 2)), 2)
        out[..., :2] = sp * (p[..., :2] - half) + half + tp
        if p.shape[-1] == 3:
            out[..., 2] = p[..., 2] * sp[..., 0]
        return out

    batch["vertices_crop"] = move(batch["vertices_crop"])
    batch["landmarks_crop"] = move(batch["landmarks_crop"])
    batch["crop"] = CropBatch.from_packed(batch["crop"]).then_zoom(s, t, size).packed()
    return batch
