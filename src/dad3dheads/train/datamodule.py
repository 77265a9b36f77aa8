"""The training data: DAD-3DHeads samples (cached and augmented as whole batches when
``data.cache``), real 2D-only photos mixed in, oversampling, the loaders."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch import Tensor

from ..data.format import split_file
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

log = logging.getLogger(__name__)

__all__ = ["DAD3DDataModule"]


class DAD3DDataModule(L.LightningDataModule):
    def __init__(self, cfg: ExperimentConfig) -> None:
        super().__init__()
        self.cfg = cfg
        head, self.assets = load_assets(cfg)
        self._cache: dict[str, CachedSplit] = {}
        self._cache_source: dict[str, DAD3DHeadsDataset] = {}  # the records each was built from
        self.head = head
        self.mirror: tuple[Tensor, Tensor] | None = None
        d = cfg.data
        if d.aug_flip > 0 or (d.real_train and d.real_flip > 0):  # needs a symmetric model
            try:
                self.mirror = mirror_maps(head.v_template, self.assets)
            except ValueError as exc:
                raise InputError(
                    f"data.aug_flip / real_flip need a symmetric head model: {exc}"
                ) from exc

    def _dataset(self, split: str, train: bool, normalize: bool = True) -> DAD3DHeadsDataset:
        d = self.cfg.data
        return DAD3DHeadsDataset(
            d.root,
            split,
            self.assets,
            image_size=self.cfg.model.image_size,
            train=train,
            heatmap_sigma=d.heatmap_sigma,
            seed=None,
            normalize=normalize,
        )

    def _cached(self, split: str) -> CachedSplit:
        if split not in self._cache:
            ds = self._dataset(split, False, normalize=False)
            cache_dir = Path(self.cfg.trainer.out_dir) / "cache"
            self._cache[split] = CachedSplit.build(ds, cache_dir, self.cfg.data.num_workers)
            self._cache_source[split] = ds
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
        """Training batches: the flip (``data.aug_flip``); cached batches also: zoom, shift
        and colour (training only), normalisation, visibility, heatmaps."""
        S = self.cfg.model.image_size
        a = self.cfg.data
        training = self.trainer is not None and self.trainer.training
        flipped = training and self.mirror is not None
        if flipped:
            if "sample_3d" in batch and a.real_train:  # each kind of sample its own share
                is_3d = batch["sample_3d"] > 0
                batch = flip_batch(batch, S, self.mirror, a.aug_flip, eligible=is_3d)  # type: ignore[arg-type]
                batch = flip_batch(batch, S, self.mirror, a.real_flip, eligible=~is_3d)  # type: ignore[arg-type]
            else:
                batch = flip_batch(batch, S, self.mirror, a.aug_flip)  # type: ignore[arg-type]
        if a.cache:
            if training:
                batch = augment_batch(
                    batch, S, zoom=a.aug_zoom, shift=a.aug_shift, color=a.aug_color
                )
            batch["image"] = normalize_batch(batch["image"])
        elif not flipped:  # the per-sample pipeline's visibility and heatmaps stand
            return batch
        lc = batch["landmarks_crop"]
        visible = in_crop(lc, S)
        batch["landmarks_visible"] = visible
        batch["heatmaps"] = batch_heatmaps(lc, visible, S, 4, a.heatmap_sigma)
        return batch

    def sample_weights(self, dataset: DAD3DHeadsDataset) -> Tensor:
        """Per training sample, its ``data.oversample`` weight (1 for unlisted values).

        A ``ValueError`` names the split file when a record lacks the attribute or a
        listed value never occurs (a typo would otherwise oversample nothing)."""
        d = self.cfg.data
        name = d.oversample_attribute
        where = split_file(dataset.dataset_dir, dataset.split)
        values = []
        for rec in dataset.records:
            attrs = rec.attributes or {}
            if name not in attrs:
                raise InputError(
                    f"{where}: {rec.item_id} has no attribute {name!r} "
                    f"(data.oversample_attribute), needed by data.oversample"
                )
            values.append(str(attrs[name]).lower())
        weights = {str(k).lower(): float(v) for k, v in d.oversample.items()}
        unseen = sorted(set(weights) - set(values))
        if unseen:
            raise InputError(
                f"{where}: data.oversample lists {name} values {unseen} that no training "
                f"sample has; its values: {sorted(set(values))}"
            )
        return torch.tensor([weights.get(v, 1.0) for v in values], dtype=torch.float64)

    def train_dataloader(self) -> Any:
        d = self.cfg.data
        if d.cache:
            ds: Any = self._cached(d.train_split)
            records = self._cache_source[d.train_split]
        else:
            ds = records = self._dataset(d.train_split, True)
        if d.real_train:  # mixed batches: a fixed share of 2D-only real photos in each
            if d.oversample:
                raise InputError("data.oversample and data.real_train cannot be combined")
            real = self._real_files(d.real_train)
            k = round(d.real_share * d.batch_size)
            mixed = MixedBatchSampler(len(ds), len(real), d.batch_size, k, self.cfg.trainer.seed)
            return torch.utils.data.DataLoader(
                CachedSplit.concat([ds, real]), batch_sampler=mixed, num_workers=0
            )
        sampler: torch.utils.data.Sampler[int] | None = None
        if d.oversample:  # with replacement, an epoch's worth of draws
            if d.cache and ds.item_ids != [r.item_id for r in records.records]:
                raise InputError(  # the weights index the split's records
                    f"{split_file(records.dataset_dir, d.train_split)}: the preprocessing "
                    "cache does not hold the split's samples in its order"
                )
            w = self.sample_weights(records)
            sampler = torch.utils.data.WeightedRandomSampler(w.tolist(), len(w), replacement=True)
        return torch.utils.data.DataLoader(
            ds,
            batch_size=d.batch_size,
            shuffle=sampler is None,
            sampler=sampler,
            num_workers=0 if d.cache else d.num_workers,
            drop_last=True,
            persistent_workers=not d.cache and d.num_workers > 0,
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
        ds = self._dataset(self.cfg.data.val_split, False)
        return torch.utils.data.DataLoader(
            ds, batch_size=self.cfg.data.batch_size, num_workers=self.cfg.data.num_workers
        )
