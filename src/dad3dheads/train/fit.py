"""Running an experiment: ``dad3d train``."""

from __future__ import annotations

import json
import logging
from datetime import timedelta
from pathlib import Path
from typing import Any

import lightning as L

from .config import ExperimentConfig
from .ema import NetEMA
from .module import DAD3DDataModule, DAD3DLightning

log = logging.getLogger(__name__)

__all__ = ["fit", "init_weights"]


def init_weights(module: DAD3DLightning, path: str | Path) -> None:
    """Start ``module``'s network from the weights of the dad3d checkpoint ``path`` (its
    moving average when it kept one): ``model.init_from``. A ``ValueError`` names the
    file when its head model or network differs from the config's."""
    from .predict import load_checkpoint

    source = load_checkpoint(path)
    if source.head_model_hash != module.head_model_hash or source.spec != module.spec:
        raise ValueError(
            f"{path}: model.init_from was trained with head model "
            f"{source.head_model_name!r} and parameters {source.spec.fields}, "
            f"this config has {module.head_model_name!r} and {module.spec.fields}"
        )
    try:
        module.net.load_state_dict(source.net.state_dict())
    except RuntimeError as exc:
        raise ValueError(
            f"{path}: model.init_from's network differs from the config's ({exc})"
        ) from exc
    log.info("network weights from %s", path)


def fit(cfg: ExperimentConfig, resume: str | None = None, progress: bool = True) -> Path:
    """Train; returns the best checkpoint's path. The resolved config is saved beside it."""
    L.seed_everything(cfg.trainer.seed, workers=True)
    out = Path(cfg.trainer.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
    init = cfg.model.init_from
    module = DAD3DLightning(cfg.to_dict(), init_pretrained=not init)
    if init:
        init_weights(module, init)
    data = DAD3DDataModule(cfg)
    ckpt = L.pytorch.callbacks.ModelCheckpoint(
        dirpath=out / "checkpoints",
        filename="best",
        monitor=cfg.trainer.monitor,
        mode="min",
        save_last=True,
    )
    loggers: list[Any] = [L.pytorch.loggers.CSVLogger(out, name="logs")]
    try:
        import tensorboard  # noqa: F401

        loggers.append(L.pytorch.loggers.TensorBoardLogger(out, name="tb"))
    except ImportError:
        log.info("tensorboard not installed: CSV logs only")
    callbacks: list[Any] = [ckpt, L.pytorch.callbacks.LearningRateMonitor()]
    if cfg.optim.ema_decay > 0:
        callbacks.append(NetEMA(cfg.optim.ema_decay))
    t = cfg.trainer
    trainer = L.Trainer(
        max_epochs=t.max_epochs,
        max_time=timedelta(minutes=t.max_time_minutes) if t.max_time_minutes else None,
        accelerator=t.accelerator,
        devices=t.devices,
        num_nodes=t.num_nodes,
        strategy=t.strategy,
        precision=t.precision,  # type: ignore[arg-type]
        default_root_dir=out,
        callbacks=callbacks,
        logger=loggers,
        log_every_n_steps=t.log_every_n_steps,
        enable_progress_bar=progress,
    )
    trainer.fit(module, datamodule=data, ckpt_path=resume)
    return Path(ckpt.best_model_path or ckpt.last_model_path)
