"""Running an experiment: ``dad3d train``."""

from __future__ import annotations

import contextlib
import json
import logging
import pickle
import sys
from datetime import timedelta
from pathlib import Path
from typing import Any

import lightning as L
import torch

from ..errors import InputError
from ..io import atomic_write_bytes
from .config import ExperimentConfig
from .datamodule import DAD3DDataModule
from .ema import NetEMA
from .module import DAD3DLightning

log = logging.getLogger(__name__)

__all__ = [
    "check_resume_fits",
    "check_training_batches",
    "fit",
    "init_weights",
    "read_resume_checkpoint",
]


def init_weights(module: DAD3DLightning, path: str | Path) -> None:
    """Start ``module``'s network from the weights of the dad3d checkpoint ``path`` (its
    moving average when it kept one): ``model.init_from``. An ``InputError`` names the
    file when its head model or network differs from the config's."""
    from ..model.checkpoint import load_model as load_checkpoint

    source = load_checkpoint(path)
    if source.head_model_hash != module.head_model_hash or source.spec != module.spec:
        raise InputError(
            f"{path}: model.init_from was trained with head model "
            f"{source.head_model_name!r} and parameters {source.spec.fields}, "
            f"this config has {module.head_model_name!r} and {module.spec.fields}"
        )
    try:
        module.net.load_state_dict(source.net.state_dict())
    except RuntimeError as exc:
        raise InputError(
            f"{path}: model.init_from's network differs from the config's ({exc})"
        ) from exc
    log.info("network weights from %s", path)


def _unreadable(exc: Exception) -> str:
    """Why ``torch.load(..., weights_only=True)`` refused a file, in one line."""
    if isinstance(exc, pickle.UnpicklingError):
        skip = ("Weights only load failed", "Check the documentation", "Please file an issue")
        detail = " ".join(
            line.strip()
            for line in str(exc).splitlines()
            if line.strip() and not line.strip().startswith(skip)
        )
        return (
            "refused unread: it holds more than tensors and plain data, and a checkpoint "
            f"is read as tensors and plain data only so that no file runs code; {detail}"
        )
    if isinstance(exc, EOFError):
        return "the file is empty or cut short"
    if isinstance(exc, RuntimeError) and "zip archive" in str(exc):
        return f"a damaged or cut-short PyTorch file ({str(exc).split('.')[0]})"
    return "not a file torch.save wrote"  # the unpickler's own error (a KeyError...) says less


#: what a checkpoint Lightning wrote during training holds besides the weights
_TRAINING_STATE = ("state_dict", "optimizer_states", "loops", "epoch", "global_step")


def read_resume_checkpoint(path: str | Path) -> dict[str, Any]:
    """The contents of ``dad3d train --resume`` ``path``, or an ``InputError`` naming the
    file: missing, unreadable, a pickle that names code (never run: the file is read as
    tensors and plain data only), or not a ``dad3d train`` checkpoint (a slim export
    from ``dad3d export`` holds weights but no training state)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file (--resume)")
    if not path.is_file():
        raise InputError(f"{path}: not a file (--resume takes a checkpoint file, e.g. last.ckpt)")
    what = "not a dad3d training checkpoint"
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise InputError(f"{path}: {what} ({_unreadable(exc)})") from exc
    if not isinstance(ckpt, dict):
        raise InputError(f"{path}: {what} (it holds a {type(ckpt).__name__}, not a mapping)")
    if not isinstance(ckpt.get("dad3d"), dict):
        raise InputError(f"{path}: {what} (no 'dad3d' entry: dad3d train did not write it)")
    missing = [k for k in _TRAINING_STATE if k not in ckpt]
    if missing:
        raise InputError(
            f"{path}: {what} (no training state: {', '.join(missing)} missing; a slim export "
            f"holds network weights only: start from them with model.init_from={path})"
        )
    if not isinstance(ckpt["state_dict"], dict):
        raise InputError(f"{path}: {what} (its state_dict is not a mapping)")
    return ckpt


def check_resume_fits(path: str | Path, ckpt: dict[str, Any], module: DAD3DLightning) -> None:
    """An ``InputError`` naming ``path`` when the ``--resume`` checkpoint's head model or
    weights do not fit the network of this config (Lightning would fail mid-start)."""
    meta = ckpt["dad3d"]
    want = str(meta.get("head_model_sha256") or "")
    if want and module.head_model_hash and want != module.head_model_hash:
        raise InputError(
            f"{path}: trained with head model {meta.get('head_model')!r} of content hash "
            f"{want[:12]}..., this config's {module.cfg.model.head_model!r} has "
            f"{module.head_model_hash[:12]}..."
        )
    # (checkpoints from before the network moved into module.model keep it under "net.")
    theirs = {
        ("model." + k if k.startswith("net.") else k): v for k, v in ckpt["state_dict"].items()
    }
    ours = module.state_dict()
    problems = [f"missing {k}" for k in ours if k not in theirs]
    problems += [f"unexpected {k}" for k in theirs if k not in ours]
    problems += [
        f"{k}: {tuple(getattr(v, 'shape', ()))} there, {tuple(ours[k].shape)} here"
        for k, v in theirs.items()
        if k in ours and tuple(getattr(v, "shape", ())) != tuple(ours[k].shape)
    ]
    if problems:
        more = f"; {len(problems) - 3} more" if len(problems) > 3 else ""
        shown = "; ".join(problems[:3]) + more
        raise InputError(
            f"{path}: its network differs from this config's ({shown}); resume with the "
            "config the run was started with (its config.json)"
        )


def _batch_sizes(cfg: ExperimentConfig) -> tuple[int, str]:
    """How many samples of the training split each batch takes, and how it is made up."""
    d = cfg.data
    if d.real_train:
        real = round(d.real_share * d.batch_size)
        return d.batch_size - real, (
            f"each batch of data.batch_size={d.batch_size} takes {d.batch_size - real} of them "
            f"beside {real} of data.real_train (data.real_share={d.real_share})"
        )
    return d.batch_size, f"data.batch_size={d.batch_size}"


def _largest_batch(cfg: ExperimentConfig, available: int) -> int:
    """The largest ``data.batch_size`` (up to the configured one) that makes a batch of
    ``available`` training samples per process, 0 when none does."""
    d = cfg.data
    for size in range(d.batch_size, 0, -1):
        if not d.real_train:
            if size <= available:
                return size
            continue
        real = round(d.real_share * size)
        if 1 <= real < size and size - real <= available:
            return size
    return 0


def check_training_batches(cfg: ExperimentConfig, processes: int = 1) -> int:
    """The number of training samples, or an ``InputError`` (naming the split file) when
    the training split cannot fill one batch: incomplete batches are dropped
    (``drop_last``), so training would end at once with nothing learned. The validation
    split must hold a sample too (``trainer.monitor`` ranks checkpoints by it).
    ``processes``: data-parallel processes, each training on its share of the split."""
    from ..data.format import read_split, resolve_root, split_file

    d = cfg.data
    root = resolve_root(d.root)
    where = split_file(root, d.train_split)
    n = len(read_split(root, d.train_split))
    if n == 0:
        raise InputError(f"{where}: the training split {d.train_split!r} has no samples")
    per_process = -(-n // processes)  # a distributed sampler pads each share to this
    need, how = _batch_sizes(cfg)
    if per_process < need:
        shared = (
            f", {per_process} for each of {processes} processes "
            "(trainer.devices x trainer.num_nodes)"
            if processes > 1
            else ""
        )
        fits = _largest_batch(cfg, per_process)
        hint = (
            f"use a smaller batch, data.batch_size={fits} (or fewer), or more samples"
            if fits
            else "add training samples"
        )
        raise InputError(
            f"{where}: the training split {d.train_split!r} has {n} sample"
            f"{'s' if n != 1 else ''}{shared}, fewer than one batch ({how}); incomplete "
            f"batches are dropped (drop_last), so not one training step would run: {hint}"
        )
    val = len(read_split(root, d.val_split))
    if val == 0:
        raise InputError(
            f"{split_file(root, d.val_split)}: the validation split {d.val_split!r} has no "
            f"samples; checkpoints are ranked by its {cfg.trainer.monitor}"
        )
    return n


class StderrProgressBar(L.pytorch.callbacks.TQDMProgressBar):
    """Lightning's progress bars on stderr (it writes them to stdout), so that stdout
    holds only results: ``dad3d train ... > log`` keeps the bars on the terminal."""

    def init_sanity_tqdm(self) -> Any:
        with contextlib.redirect_stdout(sys.stderr):
            return super().init_sanity_tqdm()

    def init_train_tqdm(self) -> Any:
        with contextlib.redirect_stdout(sys.stderr):
            return super().init_train_tqdm()

    def init_validation_tqdm(self) -> Any:
        with contextlib.redirect_stdout(sys.stderr):
            return super().init_validation_tqdm()

    def init_predict_tqdm(self) -> Any:
        with contextlib.redirect_stdout(sys.stderr):
            return super().init_predict_tqdm()

    def init_test_tqdm(self) -> Any:
        with contextlib.redirect_stdout(sys.stderr):
            return super().init_test_tqdm()


def fit(cfg: ExperimentConfig, resume: str | Path | None = None, progress: bool = True) -> Path:
    """Train; returns the best checkpoint's path (else the last one's). The resolved config
    is saved beside it.

    An ``InputError`` before anything is trained or written when the ``resume`` file is
    not a ``dad3d train`` checkpoint of this network, or when the training split cannot
    fill one batch; and after training when no checkpoint was written."""
    resume_ckpt = read_resume_checkpoint(resume) if resume is not None else None
    out = Path(cfg.trainer.out_dir)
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
    if progress:
        callbacks.append(StderrProgressBar())
    t = cfg.trainer
    trainer = L.Trainer(
        max_epochs=t.max_epochs,
        max_time=timedelta(minutes=t.max_time_minutes) if t.max_time_minutes else None,
        accelerator=t.accelerator,
        devices=t.devices,
        num_nodes=t.num_nodes,
        strategy=t.strategy,
        sync_batchnorm=t.sync_batchnorm,
        precision=t.precision,  # type: ignore[arg-type]
        default_root_dir=out,
        callbacks=callbacks,
        logger=loggers,
        log_every_n_steps=t.log_every_n_steps,
        enable_progress_bar=progress,
        # the data module gives each process its share of the global batches itself
        # (train/sampling.py): the same batches for any number of processes
        use_distributed_sampler=False,
    )
    if t.sync_batchnorm and isinstance(trainer.accelerator, L.pytorch.accelerators.CPUAccelerator):
        raise InputError(
            "trainer.sync_batchnorm=true needs GPUs (torch's SyncBatchNorm runs on CUDA "
            "only); on the CPU each process normalises its own share of the batch"
        )
    check_training_batches(cfg, trainer.num_devices * trainer.num_nodes)

    L.seed_everything(cfg.trainer.seed, workers=True)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "config.json", json.dumps(cfg.to_dict(), indent=2).encode())
    init = cfg.model.init_from
    module = DAD3DLightning(cfg.to_dict(), init_pretrained=not init)
    if init:
        init_weights(module, init)
    if resume is not None and resume_ckpt is not None:
        check_resume_fits(resume, resume_ckpt, module)
        resume_ckpt = None  # Lightning reads the file again, as tensors and plain data only
    data = DAD3DDataModule(cfg)
    trainer.fit(
        module,
        datamodule=data,
        ckpt_path=str(resume) if resume is not None else None,
        weights_only=True,
    )
    best = ckpt.best_model_path or ckpt.last_model_path
    if not best or not Path(best).is_file():
        raise InputError(
            f"{out}: training ended without writing a checkpoint "
            f"(epochs run: {trainer.current_epoch}, steps: {trainer.global_step}); "
            "nothing was trained to keep"
        )
    return Path(best)
