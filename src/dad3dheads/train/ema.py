"""An exponential moving average of the network's weights (``optim.ema_decay``).

After every optimiser step the average moves towards the trained weights:
``ema += (1 - d) (w - ema)``, with ``d = min(ema_decay, (1 + n) / (10 + n))``
at step ``n`` so that the first steps do not leave the initial weights in it.
Validation runs on the average (so ``val_loss`` and ``best.ckpt`` rank it),
and every checkpoint carries it as ``checkpoint["dad3d"]["ema_state_dict"]``
beside the trained weights in ``state_dict`` (which resume uses).
:func:`dad3dheads.model.checkpoint.load_model` loads the average when it is
there.

Only floating-point tensors of ``pl_module.net`` are averaged: BatchNorm's
running statistics are, its integer step counter is not (an average of
integers would be truncated), and the head-model layer is fixed.

Lightning's own ``EMAWeightAveraging`` averages every buffer of the whole
module, including integer index buffers, which is why this one exists.
"""

from __future__ import annotations

import logging
from typing import Any

import lightning as L
import torch
from torch import Tensor

from ..errors import InputError

log = logging.getLogger(__name__)

__all__ = ["EMA_KEY", "NetEMA"]

#: where a checkpoint keeps the averaged network weights (inside ``checkpoint["dad3d"]``)
EMA_KEY = "ema_state_dict"


class NetEMA(L.Callback):
    """The moving average of ``pl_module.net``'s floating-point weights (module docstring)."""

    def __init__(self, decay: float) -> None:
        if not 0.0 < decay < 1.0:
            raise InputError(f"optim.ema_decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.updates = 0
        self.shadow: dict[str, Tensor] | None = None
        self._backup: dict[str, Tensor] | None = None

    @staticmethod
    def _tensors(pl_module: Any) -> dict[str, Tensor]:
        return {k: v for k, v in pl_module.net.state_dict().items() if torch.is_floating_point(v)}

    @classmethod
    def _snapshot(cls, pl_module: Any) -> dict[str, Tensor]:
        return {k: v.detach().clone() for k, v in cls._tensors(pl_module).items()}

    def on_fit_start(self, trainer: L.Trainer, pl_module: Any) -> None:
        current = self._tensors(pl_module)
        if self.shadow is None:  # not restored from a checkpoint
            self.shadow = self._snapshot(pl_module)
        else:
            if self.shadow.keys() != current.keys():
                raise InputError("the checkpoint's EMA weights do not fit this network")
            self.shadow = {k: v.to(current[k].device) for k, v in self.shadow.items()}

    def current_decay(self) -> float:
        return min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))

    @torch.no_grad()
    def on_train_batch_end(
        self, trainer: L.Trainer, pl_module: Any, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        assert self.shadow is not None
        current = self._tensors(pl_module)
        keys = list(self.shadow)
        torch._foreach_lerp_(
            [self.shadow[k] for k in keys],
            [current[k].detach() for k in keys],
            1.0 - self.current_decay(),
        )
        self.updates += 1

    def _swap_in(self, pl_module: Any) -> None:
        if self.shadow is None or self._backup is not None:
            return
        self._backup = self._snapshot(pl_module)
        for k, v in self._tensors(pl_module).items():
            v.copy_(self.shadow[k])

    def _swap_out(self, pl_module: Any) -> None:
        if self._backup is None:
            return
        for k, v in self._tensors(pl_module).items():
            v.copy_(self._backup[k])
        self._backup = None

    def on_validation_epoch_start(self, trainer: L.Trainer, pl_module: Any) -> None:
        if trainer.state.fn == "fit":
            self._swap_in(pl_module)

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: Any) -> None:
        self._swap_out(pl_module)

    def on_train_end(self, trainer: L.Trainer, pl_module: Any) -> None:
        self._swap_out(pl_module)

    def on_save_checkpoint(
        self, trainer: L.Trainer, pl_module: Any, checkpoint: dict[str, Any]
    ) -> None:
        if self.shadow is not None:
            meta = checkpoint.setdefault("dad3d", {})
            meta[EMA_KEY] = {k: v.detach().cpu().clone() for k, v in self.shadow.items()}
            meta["ema"] = {"decay": self.decay, "updates": self.updates}

    def on_load_checkpoint(
        self, trainer: L.Trainer, pl_module: Any, checkpoint: dict[str, Any]
    ) -> None:
        # Lightning restores the module's weights before the callbacks
        meta = checkpoint.get("dad3d", {})
        if EMA_KEY not in meta:
            log.warning("the checkpoint has no EMA weights: the average starts from its weights")
            self.shadow = self._snapshot(pl_module)
            self.updates = 0
            return
        device = next(pl_module.net.parameters()).device
        self.shadow = {k: v.to(device) for k, v in meta[EMA_KEY].items()}
        self.updates = int(meta.get("ema", {}).get("updates", 0))
