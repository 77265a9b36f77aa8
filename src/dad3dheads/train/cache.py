"""Preprocessed splits in memory and batch-level augmentation (no loader bottleneck on CPUs).

Decoding a 384 px PNG, warping it and reading a 4,570-vertex JSON annotation
costs more than a MobileNetV2 step at 128 px on two cores, so with
``data.cache: true`` each split is preprocessed ONCE by
:class:`~dad3dheads.data.torch_dataset.DAD3DHeadsDataset` (at the evaluation
bbox extension), kept as tensors (images as uint8) and saved under
``trainer.out_dir/cache`` keyed by the split file's size and mtime and the
crop size. Its training batches get no random box extension; the batch
augmentation that both pipelines share (``DAD3DDataModule.on_after_batch_transfer``:
:func:`~dad3dheads.train.augment.augment_batch`, re-exported here with
:func:`~dad3dheads.train.augment.flip_batch` and
:func:`~dad3dheads.train.augment.normalize_batch`) zooms about the crop centre and
shifts (the published random bbox extension, 0.05-0.15 of the box per side, moves
the box edges by up to +-5 % of the crop, which this covers), with every crop-pixel
target and the crop transform moved exactly with the image, and jitters brightness /
contrast; heatmaps are made from the (moved) landmarks in the batch. With
``data.cache: false`` each sample is read and cropped every epoch, with its random
box, and goes through the same batch step.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, ClassVar

import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, Sampler

from ..data.format import split_file
from ..data.torch_dataset import DAD3DHeadsDataset
from ..errors import InputError
from ..io import atomic_path
from .augment import augment_batch, flip_batch, normalize_batch

log = logging.getLogger(__name__)

__all__ = [
    "CachedSplit",
    "MixedBatchSampler",
    "augment_batch",
    "flip_batch",
    "normalize_batch",
]

_KEYS = (
    "vertices",
    "vertices_crop",
    "landmarks_crop",
    "rotation",
    "model_view",
    "crop",
    "bbox",
    "anchor",
    "intrinsics",
    "image_size",
    "sample_3d",
    "point_weight",
    "rotation_weight",
)
#: per-sample supervision masks a 3D sample gets (a 2D-only one: see :meth:`CachedSplit.build_2d`)
_FULL_SUPERVISION = {"sample_3d": 1.0, "rotation_weight": 1.0}


class CachedSplit(Dataset):
    """A preprocessed split: ``image`` uint8 ``(N, 3, S, S)`` plus the per-sample targets."""

    def __init__(self, tensors: dict[str, Tensor], item_ids: list[str]) -> None:
        self.tensors = tensors
        self.item_ids = item_ids

    def __len__(self) -> int:
        return len(self.item_ids)

    def __getitem__(self, index: int) -> dict[str, Any]:
        out: dict[str, Any] = {k: v[index] for k, v in self.tensors.items()}
        out["item_id"] = self.item_ids[index]
        return out

    @staticmethod
    def _key(dataset: DAD3DHeadsDataset) -> str:
        path = split_file(dataset.dataset_dir, dataset.split)
        st = path.stat()
        text = f"{path.resolve()}|{st.st_size}|{st.st_mtime_ns}|{dataset.image_size}|v3"
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @classmethod
    def build(
        cls, dataset: DAD3DHeadsDataset, cache_dir: str | Path | None = None, workers: int = 0
    ) -> CachedSplit:
        """Preprocess every sample of ``dataset`` (or load the saved cache of the same split)."""
        if dataset.train or dataset.normalize:
            raise InputError(
                "cache the evaluation preprocessing without normalisation "
                "(train=False, normalize=False); batches are augmented and normalised later"
            )
        path = None
        if cache_dir is not None:
            path = Path(cache_dir) / f"{dataset.split}-{cls._key(dataset)}.pt"
            if path.is_file():
                data = torch.load(path, map_location="cpu", weights_only=True)
                log.info("loaded cached split %s (%d samples)", path, len(data["item_ids"]))
                return cls(data["tensors"], data["item_ids"])
        parts: dict[str, list[Tensor]] = {k: [] for k in ("image", *_KEYS)}
        ids: list[str] = []
        loader = DataLoader(dataset, batch_size=64, num_workers=workers)
        for batch in loader:
            if "vertices" not in batch:
                raise InputError(
                    f"{dataset.dataset_dir}: split {dataset.split!r} has no annotations"
                )
            parts["image"].append((batch["image"] * 255).round().clamp(0, 255).to(torch.uint8))
            n = batch["image"].shape[0]
            for k, v in _FULL_SUPERVISION.items():
                batch[k] = torch.full((n,), v)
            batch["point_weight"] = torch.ones(n, batch["landmarks_crop"].shape[1])
            for k in _KEYS:
                parts[k].append(batch[k])
            ids.extend(batch["item_id"])
        tensors = {k: torch.cat(v) for k, v in parts.items()}
        _save(path, tensors, ids)
        return cls(tensors, ids)

    @classmethod
    def build_2d(
        cls,
        dataset: Any,
        num_vertices: int,
        cache_dir: str | Path | None = None,
        workers: int = 0,
        pose: Callable[[Tensor, Tensor], Tensor] | None = None,
        pose_weight: float = 0.0,
        key: str = "",
    ) -> CachedSplit:
        """Preprocess a 2D-only :class:`~dad3dheads.data.landmarks2d.Landmark2DDataset`
        into the tensors of a 3D split, so both mix in one batch.

        The 3D targets are placeholders that ``sample_3d = 0`` masks out of every
        3D loss (vertices zero, model-view identity, a camera whose principal
        point and anchor are the image centre, so that the viewing ray is the
        optical axis). ``pose``, given, maps the images' landmarks ``(N, 68, 2)``
        and ``point_weight`` ``(N, 68)`` to rotations ``(N, 3, 3)`` (a head-model
        fit): they become the rotation targets, with ``rotation_weight =
        pose_weight`` (0 for a sample with a yaw label, which the yaw loss
        poses instead); otherwise the rotation is the identity with weight 0.
        ``key`` names what the cache depends on besides the samples (e.g. the
        jaw weight and the fitter).
        """
        path = None
        if cache_dir is not None:
            text = "|".join(
                [*dataset.item_ids, str(dataset.image_size), key, str(pose_weight), "v4"]
            )
            digest = hashlib.sha256(text.encode()).hexdigest()[:16]
            path = Path(cache_dir) / f"landmarks2d-{digest}.pt"
            if path.is_file():
                data = torch.load(path, map_location="cpu", weights_only=True)
                log.info("loaded cached 2D split %s (%d samples)", path, len(data["item_ids"]))
                return cls(data["tensors"], data["item_ids"])
        parts: dict[str, list[Tensor]] = {}
        ids: list[str] = []
        images: list[Tensor] = []
        for batch in DataLoader(dataset, batch_size=64, num_workers=workers):
            images.append((batch["image"] * 255).round().clamp(0, 255).to(torch.uint8))
            for k in ("crop", "bbox", "image_size", "landmarks_crop", "landmarks_image"):
                parts.setdefault(k, []).append(batch[k])
            for k in ("point_weight", "yaw", "yaw_weight", "yaw_beyond"):
                parts.setdefault(k, []).append(batch[k])
            ids.extend(batch["item_id"])
        t = {k: torch.cat(v) for k, v in parts.items()}
        N = len(ids)
        size = t["image_size"]  # (N, 2) W, H
        centre = size / 2
        if pose is not None:
            # a sample with a yaw label (AFLW) is posed by it, not by a fit to its few points
            fitted = t["yaw_weight"] == 0
            rotation = torch.eye(3).expand(N, 3, 3).clone()
            if bool(fitted.any()):
                rotation[fitted] = pose(
                    t["landmarks_image"][fitted].double(), t["point_weight"][fitted].double()
                ).float()
            rotation_weight = float(pose_weight) * fitted.float()
        else:
            rotation = torch.eye(3).expand(N, 3, 3).clone()
            rotation_weight = torch.zeros(N)
        focal = size.max(dim=1).values
        tensors = {
            "image": torch.cat(images),
            "vertices": torch.zeros(N, num_vertices, 3),
            "vertices_crop": torch.zeros(N, num_vertices, 2),
            "landmarks_crop": t["landmarks_crop"],
            "rotation": rotation,
            "model_view": torch.eye(4).expand(N, 4, 4).clone(),
            "crop": t["crop"],
            "bbox": t["bbox"],
            "anchor": centre.double(),
            "intrinsics": torch.stack([focal, focal, centre[:, 0], centre[:, 1]], 1).double(),
            "image_size": size,
            "sample_3d": torch.zeros(N),
            "point_weight": t["point_weight"],
            "rotation_weight": rotation_weight,
            "yaw": t["yaw"],
            "yaw_weight": t["yaw_weight"],
            "yaw_beyond": t["yaw_beyond"],
        }
        _save(path, tensors, ids)
        return cls(tensors, ids)

    #: per-sample targets that only some splits have, with the value that turns their
    #: loss off for the others (a yaw label alone: AFLW's 2D samples)
    OPTIONAL: ClassVar[dict[str, float]] = {"yaw": 0.0, "yaw_weight": 0.0, "yaw_beyond": 0.0}

    def with_optional(self) -> CachedSplit:
        """This split with every :data:`OPTIONAL` target it lacks, at its off value."""
        N = len(self.item_ids)
        extra = {k: torch.full((N,), v) for k, v in self.OPTIONAL.items() if k not in self.tensors}
        return self if not extra else CachedSplit({**self.tensors, **extra}, self.item_ids)

    @classmethod
    def concat(cls, parts: list[CachedSplit]) -> CachedSplit:
        """One split of several (same keys, shapes past the first dimension and dtypes;
        an :data:`OPTIONAL` target that some parts lack is added to them at its off value)."""
        parts = [p.with_optional() for p in parts]
        keys = set(parts[0].tensors)
        for p in parts[1:]:
            if set(p.tensors) != keys:
                raise InputError(
                    f"cannot join splits with keys {sorted(keys)} and {sorted(p.tensors)}"
                )
        tensors = {k: torch.cat([p.tensors[k] for p in parts]) for k in parts[0].tensors}
        return cls(tensors, [i for p in parts for i in p.item_ids])


def _save(path: Path | None, tensors: dict[str, Tensor], ids: list[str]) -> None:
    if path is None:
        return
    with atomic_path(path) as tmp:
        torch.save({"tensors": tensors, "item_ids": ids}, tmp)


class MixedBatchSampler(Sampler[list[int]]):
    """Batches of ``batch_size`` indices with ``second`` of them from the second part.

    The dataset is ``first`` samples followed by ``second_count`` samples (a
    :meth:`CachedSplit.concat` of two splits). An epoch goes once through the
    first part in random order (``first // (batch_size - second)`` batches,
    the rest dropped); the second part's indices are drawn from successive
    random permutations of it, so every 2D sample is seen as evenly as its
    share allows.
    """

    def __init__(
        self, first: int, second_count: int, batch_size: int, second: int, seed: int = 0
    ) -> None:
        if not 0 < second < batch_size:
            raise InputError(f"the second part's share must leave room for both, got {second}")
        if first < batch_size - second or second_count < 1:
            raise InputError("both parts need samples for at least one batch")
        self.first, self.second_count = first, second_count
        self.batch_size, self.second = batch_size, second
        self.seed, self.epoch = seed, 0
        self._stream: list[int] = []

    def __len__(self) -> int:
        return self.first // (self.batch_size - self.second)

    def __iter__(self) -> Iterator[list[int]]:
        g = torch.Generator().manual_seed(self.seed + self.epoch)
        self.epoch += 1
        order = torch.randperm(self.first, generator=g).tolist()
        k = self.batch_size - self.second
        for b in range(len(self)):
            while len(self._stream) < self.second:
                self._stream += (
                    self.first + torch.randperm(self.second_count, generator=g)
                ).tolist()
            picks, self._stream = self._stream[: self.second], self._stream[self.second :]
            yield order[b * k : (b + 1) * k] + picks
