"""The training batches of every process: the same global batches however many there are.

A step's global batch is ``world`` consecutive batches of one sequence that every
process draws alike (from ``trainer.seed`` and the epoch); process ``rank`` trains on
the ``rank``-th of them. So two processes of ``b`` samples each see, step by step, the
very samples one process of ``2 b`` sees, and DDP's averaged gradients are those of the
one process's batch (``docs/scale.md`` says where they still differ: BatchNorm's
statistics are each process's own on a CPU). Lightning is told not to put its own
distributed sampler in (``use_distributed_sampler=False``).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import torch
from torch.utils.data import Sampler

__all__ = ["EpochBatches", "RankShare"]


class EpochBatches(Sampler[list[int]]):
    """Batches of ``batch_size`` of ``n`` samples in the order of a permutation drawn from
    ``seed + epoch`` (:meth:`set_epoch`); a last, shorter batch is dropped."""

    def __init__(self, n: int, batch_size: int, seed: int = 0) -> None:
        if batch_size < 1 or n < batch_size:
            raise ValueError(f"{n} samples cannot make a batch of {batch_size}")
        self.n, self.batch_size, self.seed, self.epoch = n, batch_size, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.n // self.batch_size

    def __iter__(self) -> Iterator[list[int]]:
        g = torch.Generator().manual_seed(self.seed + self.epoch)
        order = torch.randperm(self.n, generator=g).tolist()
        b = self.batch_size
        for k in range(len(self)):
            yield order[k * b : (k + 1) * b]


class RankShare(Sampler[list[int]]):
    """Of each ``world`` consecutive batches of ``batches``, the ``rank``-th (module
    docstring); ``world = 1`` is ``batches`` itself."""

    def __init__(self, batches: Any, world: int = 1, rank: int = 0) -> None:
        if not 0 <= rank < world:
            raise ValueError(f"rank {rank} of {world} processes")
        if len(batches) < world:
            raise ValueError(f"{len(batches)} batches cannot give {world} processes one each")
        self.batches, self.world, self.rank = batches, world, rank

    def set_epoch(self, epoch: int) -> None:
        if hasattr(self.batches, "set_epoch"):
            self.batches.set_epoch(epoch)

    def __len__(self) -> int:
        return len(self.batches) // self.world

    def __iter__(self) -> Iterator[list[int]]:
        it = iter(self.batches)
        for _ in range(len(self)):
            group = [next(it) for _ in range(self.world)]
            yield group[self.rank]
