"""The training data: DAD-3DHeads samples, read and cropped each epoch (random boxes) or
preprocessed once (``data.cache``), real 2D-only photos mixed in, the loaders, and the
batch step both pipelines share (augmentation, normalisation, heatmaps)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch import Tensor

from ..data.torch_dataset import DAD3DHeadsDataset, batch_heatmaps, in_crop
from ..errors import InputError
from ..headmodel.symmetry import mirror_maps
from .cache import (
    CachedSplit,
    MixedBatchSampler,
    augment_batch,
    flip_batch,
    normalize_batch,
)
from .config import ExperimentConfig, real_files
from .module import load_assets
from .sampling import EpochBatches, RankShare

log = logging.getLogger(__name__)

__all__ = ["DAD3DDataModule"]


class DAD3DDataModule(L.LightningDataModule):
    """The loaders of both pipelines (``data.cache`` true or false) and the batch step they
    share (:meth:`on_after_batch_transfer`)."""

    def __init__(self, cfg: ExperimentConfig) -> None:
        super().__init__()
        self.cfg = cfg
        head, self.assets = load_assets(cfg)
        self._cache: dict[str, CachedSplit] = {}
        self._train_set: DAD3DHeadsDataset | None = None  # data.cache false: random boxes
        self._batches: RankShare | None = None  # the training batches of this process
        self.head = head
        self.mirror: tuple[Tensor, Tensor] | None = None
        d = cfg.data
        if d.real_train and d.real_flip > 0:  # needs a symmetric model
            try:
                self.mirror = mirror_maps(head.v_template, self.assets)
            except ValueError as exc:
                raise InputError(f"data.real_flip needs a symmetric head model: {exc}") from exc

    def _dataset(self, split: str, train: bool) -> DAD3DHeadsDataset:
        """A split's samples, crops in [0, 1] (the batch step normalises them); ``train``:
        the random box extension, seeded by ``trainer.seed`` and the epoch."""
        return DAD3DHeadsDataset(
            self.cfg.data.root,
            split,
            self.assets,
            image_size=self.cfg.model.image_size,
            train=train,
            seed=self.cfg.trainer.seed,
            normalize=False,
        )

    def set_epoch(self, epoch: int) -> None:
        """The epoch the training samples' random boxes are drawn for (``data.cache``
        false; the module calls it as each epoch starts)."""
        if self._train_set is not None:
            self._train_set.set_epoch(epoch)
        if self._batches is not None:
            self._batches.set_epoch(epoch)

    def _cached(self, split: str) -> CachedSplit:
        if split not in self._cache:
            ds = self._dataset(split, False)
            cache_dir = Path(self.cfg.trainer.out_dir) / "cache"
            self._cache[split] = CachedSplit.build(ds, cache_dir, self.cfg.data.num_workers)
        return self._cache[split]

    def _fitted_rotations(self, points: Tensor, weights: Tensor) -> Tensor:
        """Rotations ``(N, 3, 3)`` of the head model fitted to 2D landmarks (pseudo pose)."""
        from ..fitting import fitted_rotations

        return fitted_rotations(self.head, self.assets, points, weights)

    def _real_files(self, paths: str) -> CachedSplit:
        """The 2D-only split of one or more landmark JSON files (``a.json,b.json``), joined."""
        parts = [self._real(p) for p in real_files(paths)]
        return CachedSplit.concat(parts)

    def _real(self, path: str) -> CachedSplit:
        """The cached 2D-only split of a landmark JSON (one of data.real_train / real_val)."""
        if path not in self._cache:
            from ..data.landmarks2d import Landmark2DDataset, read_landmark_json

            d = self.cfg.data
            ds = Landmark2DDataset(
                read_landmark_json(path), self.cfg.model.image_size, d.real_jaw_weight
            )
            pose = self._fitted_rotations if d.real_pose_weight > 0 else None
            self._cache[path] = CachedSplit.build_2d(
                ds,
                self.head.num_vertices,
                Path(self.cfg.trainer.out_dir) / "cache",
                d.num_workers,
                pose=pose,
                pose_weight=d.real_pose_weight,
                key=f"{Path(path).resolve()}|jaw {d.real_jaw_weight}|fit 40 v1",
            )
        return self._cache[path]

    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        """Every batch of both pipelines, on its device: training batches get the flip of
        2D samples (``data.real_flip``) and the zoom, shift and colour jitter
        (``data.aug_*``); then the images are normalised and the landmarks' visibility
        and heatmaps made from the (moved) landmarks, here only."""
        S = self.cfg.model.image_size
        a = self.cfg.data
        training = self.trainer is not None and self.trainer.training
        if training and self.mirror is not None and "sample_3d" in batch:
            not_3d = batch["sample_3d"] <= 0
            batch = flip_batch(batch, S, self.mirror, a.real_flip, eligible=not_3d)
        if batch["image"].dtype != torch.uint8:  # data.cache false: crops in [0, 1]
            batch["image"] = batch["image"] * 255.0
        if training and (a.aug_zoom > 0 or a.aug_shift > 0 or a.aug_color > 0):
            batch = augment_batch(batch, S, zoom=a.aug_zoom, shift=a.aug_shift, color=a.aug_color)
        batch["image"] = normalize_batch(batch["image"])
        lc = batch["landmarks_crop"]
        visible = in_crop(lc, S)
        batch["landmarks_visible"] = visible
        batch["heatmaps"] = batch_heatmaps(lc, visible, S, 4, a.heatmap_sigma)
        return batch

    def train_dataloader(self) -> Any:
        d = self.cfg.data
        if d.cache:
            ds: Any = self._cached(d.train_split)
        else:
            ds = self._train_set = self._dataset(d.train_split, True)
            if self.trainer is not None:  # the epoch a resumed run starts at
                self.set_epoch(self.trainer.current_epoch)
        # each process its share of the same global batches (train/sampling.py)
        world = self.trainer.world_size if self.trainer is not None else 1
        rank = self.trainer.global_rank if self.trainer is not None else 0
        seed = self.cfg.trainer.seed
        if d.real_train:  # mixed batches: a fixed share of 2D-only real photos in each
            real = self._real_files(d.real_train)
            k = round(d.real_share * d.batch_size)
            mixed = MixedBatchSampler(len(ds), len(real), d.batch_size, k, seed)
            self._batches = RankShare(mixed, world, rank)
            return torch.utils.data.DataLoader(
                CachedSplit.concat([ds, real]), batch_sampler=self._batches, num_workers=0
            )
        self._batches = RankShare(EpochBatches(len(ds), d.batch_size, seed), world, rank)
        if self.trainer is not None:
            self._batches.set_epoch(self.trainer.current_epoch)
        # workers are started again each epoch, so that they see the epoch of set_epoch
        return torch.utils.data.DataLoader(
            ds,
            batch_sampler=self._batches,
            num_workers=0 if d.cache else d.num_workers,
        )

    def val_dataloader(self) -> Any:
        d = self.cfg.data
        if d.cache:
            synthetic = torch.utils.data.DataLoader(
                self._cached(d.val_split), batch_size=d.batch_size
            )
            if not d.real_val:
                return synthetic
            reals = [
                torch.utils.data.DataLoader(self._real(p), batch_size=d.batch_size)
                for p in real_files(d.real_val)
            ]
            return [synthetic, *reals]
        ds = self._dataset(d.val_split, False)
        return torch.utils.data.DataLoader(ds, batch_size=d.batch_size, num_workers=d.num_workers)
