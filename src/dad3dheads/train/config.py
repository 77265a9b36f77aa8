"""Experiment configuration: a frozen pydantic model per domain, YAML with dotted overrides.

``dad3d train --config configs/mobile.yaml trainer.max_epochs=5 optim.lr=3e-4``:
the YAML file is read, each ``key.sub=value`` override is applied, unknown keys
are errors, and the resolved config is saved next to every checkpoint.

Every value, from the file or an override, is read by its field's declared type
(:class:`~dad3dheads.model.config.Settings`): a boolean is true/false, yes/no or
1/0; a number must parse (and be finite); an optional field also takes null /
none; a string field keeps an override's text as written. Values outside a
field's range (``data.batch_size >= 1``, ``optim.lr > 0``, ...) are refused too,
naming the key, the value, what was expected and the file or override it came
from; so are settings that do not go together (``data.real_train`` without
``data.cache``, ...).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, NoReturn

import yaml
from pydantic import Field, ValidationError

from ..errors import InputError
from ..model.config import (
    Bool,
    Float,
    Int,
    MaybeFloat,
    MaybeStr,
    ModelConfig,
    Settings,
    validation_messages,
)

__all__ = [
    "DataConfig",
    "ExperimentConfig",
    "LossConfig",
    "ModelConfig",
    "OptimConfig",
    "TrainerConfig",
    "build_config",
    "load_config",
    "real_files",
]


def real_files(text: str | None) -> list[str]:
    """The files of ``data.real_train`` / ``real_val``: one path, or several joined by commas."""
    return [p.strip() for p in (text or "").split(",") if p.strip()]


#: a loss weight (0: the term is off)
Weight = Annotated[Float, Field(ge=0)]
#: a share or weight in [0, 1]
Unit = Annotated[Float, Field(ge=0, le=1)]


class DataConfig(Settings):
    root: str = "data/synth"
    train_split: str = "train"
    val_split: str = "val"
    batch_size: Annotated[Int, Field(ge=1)] = 32
    num_workers: Annotated[Int, Field(ge=0)] = 2
    heatmap_sigma: Annotated[Float, Field(gt=0)] = 2.0
    # preprocess once into memory (train/cache.py); otherwise each sample is read and
    # cropped every epoch, with the published random box extension
    cache: Bool = False
    # random zoom (1 +- aug_zoom about the crop centre), shift (+- aug_shift of the
    # crop) and brightness / contrast jitter of each training batch, in both pipelines
    # (train/augment.py augment_batch); 0: off
    aug_zoom: Annotated[Float, Field(ge=0)] = 0.1
    aug_shift: Annotated[Float, Field(ge=0)] = 0.05
    aug_color: Annotated[Float, Field(ge=0)] = 0.2
    # mixed supervision (cache: true): real photos with 2D landmarks only, JSON files
    # of data/landmarks2d.py's form (dad3d dataset import-landmarks writes them, with
    # the face detector's boxes), several joined by commas (a.json,b.json);
    # real_share of every training batch comes from them, and only the 2D losses
    # (landmark head, heatmaps, the mesh's 68 landmarks, on the points each sample
    # has), a pose term (real_pose_weight, against the pose of the head model fitted
    # to the landmarks) and, for samples with a yaw label alone (AFLW), the yaw loss
    # (loss.yaw) see those samples. real_val (one file or several, by commas) is
    # validated beside data.val_split: the first file's figures are logged as
    # val_real/..., the k-th's (k >= 2) as val_real<k>/...
    real_train: MaybeStr = None
    real_val: MaybeStr = None
    real_share: Annotated[Float, Field(gt=0, lt=1)] = 0.25
    # the weight of the jaw line (points 0-16) of 2D samples: a 2D dataset draws it
    # on the silhouette, a head model's jaw points are fixed on the skin
    real_jaw_weight: Unit = 0.25
    real_flip: Unit = 0.5  # the share of 2D samples mirrored (with all targets)
    # the weight of the rotation loss on 2D samples, relative to a 3D sample's, against
    # the fitted pose (0: no pose term for them)
    real_pose_weight: Weight = 0.0


class LossConfig(Settings):
    vertices_3d: Weight = 50.0
    landmarks: Weight = 1.0
    reprojection: Weight = 0.05
    heatmap: Weight = 1.0
    rotation: Weight = 0.0  # not in the paper: ||R_pred - R_gt||_F (losses.rotation_loss)
    # not in the paper: |yaw_pred - yaw_label| (radians) of 2D samples with a yaw label
    # alone (AFLW; a face past 90 degrees only where the prediction is short of 90)
    yaw: Weight = 0.0
    focal: Weight = 1.0  # model.rotation_frame=view only: L1 of the log focal length
    # not in the paper: L1 (crop pixels) of the decoded mesh's 68 landmarks, the
    # points the NME scores (reprojection covers all head vertices evenly)
    mesh_landmarks: Weight = 0.0
    # squared excess of the raw shape / expression / jaw outputs beyond the head
    # model's valid ranges (model.bound_coefficients)
    bounds: Weight = 1.0
    heatmap_loss: Literal["soft_iou", "awing"] = "soft_iou"


class OptimConfig(Settings):
    lr: Annotated[Float, Field(gt=0)] = 1e-3
    weight_decay: Annotated[Float, Field(ge=0)] = 0.0
    plateau_factor: Annotated[Float, Field(gt=0, lt=1)] = 0.5
    plateau_patience: Annotated[Int, Field(ge=0)] = 2
    # "plateau" (the paper's ReduceLROnPlateau on val_loss) or "cosine": linear
    # warm-up for warmup_epochs, then cosine decay to min_lr_ratio * lr by the
    # last step (for a fixed budget: trainer.max_epochs must be the real length),
    # or "cosine_time": the same decay over trainer.max_time_minutes of wall
    # clock, so a slow or busy machine still anneals fully (max_epochs is then
    # only an upper bound)
    schedule: Literal["plateau", "cosine", "cosine_time"] = "plateau"
    warmup_epochs: Annotated[Float, Field(ge=0)] = 0.0
    min_lr_ratio: Unit = 0.01
    # > 0: validate, rank and ship an exponential moving average of the weights
    # with this decay (train/ema.py); 0: off
    ema_decay: Annotated[Float, Field(ge=0, lt=1)] = 0.0


class TrainerConfig(Settings):
    max_epochs: Annotated[Int, Field(ge=1)] = 10
    max_time_minutes: MaybeFloat = Field(default=None, gt=0)  # null: no limit
    accelerator: str = "auto"
    devices: Any = "auto"  # as Lightning takes it: "auto", a count or a list of ids
    num_nodes: Annotated[Int, Field(ge=1)] = 1
    strategy: str = "auto"
    # BatchNorm statistics over the global batch, not each process's share (several
    # GPUs: torch's SyncBatchNorm runs on CUDA only; docs/scale.md)
    sync_batchnorm: Bool = False
    precision: str = "32-true"
    out_dir: str = "runs/mobile"
    # the seed of everything random in a run (the random boxes: with the epoch)
    seed: Annotated[Int, Field(ge=0, le=2**32 - 1)] = 0
    log_every_n_steps: Annotated[Int, Field(ge=1)] = 10
    # the validation figure best.ckpt is chosen by (lower is better): val_loss (the
    # synthetic split's), or e.g. val_real/nme51 with data.real_val
    monitor: str = "val_loss"


class ExperimentConfig(Settings):
    name: str = "experiment"
    model: ModelConfig = ModelConfig()
    data: DataConfig = DataConfig()
    loss: LossConfig = LossConfig()
    optim: OptimConfig = OptimConfig()
    trainer: TrainerConfig = TrainerConfig()

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump()


_SECTIONS: dict[str, type[Settings]] = {
    "model": ModelConfig,
    "data": DataConfig,
    "loss": LossConfig,
    "optim": OptimConfig,
    "trainer": TrainerConfig,
}


@dataclass(frozen=True)
class _Source:
    """Where a config's values came from, for the errors that name them (``where`` and
    ``overrides`` as :func:`build_config` takes them)."""

    where: str
    overrides: dict[str, str]

    def origin(self, key: str) -> str:
        """The override that set ``key``, else the source."""
        return f"override {self.overrides[key]!r}" if key in self.overrides else self.where

    def fail(self, key: str, problem: str) -> NoReturn:
        """Refuse the value of ``key``: an ``InputError`` naming where it came from."""
        raise InputError(f"{self.origin(key)}: {key} {problem}")


def build_config(raw: Any, where: str, overrides: dict[str, str] | None = None) -> ExperimentConfig:
    """The validated config of ``raw`` (a YAML file's mapping, with any overrides applied,
    or the config a checkpoint saved).

    ``where`` names the source in errors (the file, ``defaults``, ``checkpoint config``);
    ``overrides`` maps each ``section.key`` an override set to the override's text, so
    an error about that value names the override instead."""
    src = _Source(where, overrides or {})
    if not isinstance(raw, dict):
        raise InputError(
            f"{where}: expected a mapping of sections (model, data, ...), got {type(raw).__name__}"
        )
    name = raw.get("name", "experiment")
    if isinstance(name, bool) or not isinstance(name, str | int | float):
        raise InputError(f"{where}: name must be a string, got {name!r}")
    values: dict[str, Any] = {
        k: ({} if v is None and k in _SECTIONS else v) for k, v in raw.items()
    }
    try:
        cfg = ExperimentConfig.model_validate({**values, "name": str(name)})
    except ValidationError as exc:
        raise InputError("; ".join(validation_messages(exc, _SECTIONS, src.origin))) from None
    _check_data(cfg, src)
    _check_optim(cfg, src)
    return cfg


def _check_data(cfg: ExperimentConfig, src: _Source) -> None:
    """The real-photo settings together (and the monitor, which may name a real-photo
    metric)."""
    d = cfg.data
    if (d.real_train or d.real_val) and not d.cache:
        src.fail("data.real_train" if d.real_train else "data.real_val", "needs data.cache: true")
    if d.real_train and not 1 <= round(d.real_share * d.batch_size) < d.batch_size:
        src.fail(
            "data.real_share",
            f"{d.real_share} of batch {d.batch_size} leaves no room for both kinds of sample",
        )
    prefix = cfg.trainer.monitor.partition("/")[0]
    if prefix.startswith("val_real"):
        k = int(prefix[len("val_real") :] or 1) if prefix[len("val_real") :].isdigit() else 0
        if not 1 <= k <= len(real_files(d.real_val)):
            src.fail(
                "trainer.monitor",
                f"{cfg.trainer.monitor!r} needs data.real_val with at least {max(k, 1)} file(s)",
            )


def _check_optim(cfg: ExperimentConfig, src: _Source) -> None:
    """What the schedule needs."""
    if cfg.optim.schedule == "cosine_time" and not cfg.trainer.max_time_minutes:
        src.fail(
            "optim.schedule", "cosine_time decays over trainer.max_time_minutes, which is not set"
        )


def _scalar(text: str) -> Any:
    """A YAML scalar, with numbers such as ``3e-4`` (YAML 1.1 reads them as strings) as floats."""
    value = yaml.safe_load(text)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def load_config(path: str | Path | None, overrides: Sequence[str] = ()) -> ExperimentConfig:
    """Read a YAML config (or the defaults), apply ``section.key=value`` overrides, validate.

    Every value is checked against its field's type (an ``InputError`` names the key, the
    value, the type expected, and the config file or the override it came from). An
    override's value is read by its field's type from the text as written
    (``data.train_split=010`` stays ``010``); a field of any type (``trainer.devices``)
    reads it as YAML (``[0, 1]``)."""
    raw: Any = {}
    where = str(path) if path else "defaults"
    if path:
        try:
            raw = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        except OSError as exc:
            raise InputError(f"{path}: cannot read ({exc.strerror})") from exc
        except UnicodeDecodeError as exc:
            raise InputError(f"{path}: not a UTF-8 text file ({exc.reason})") from None
        except yaml.YAMLError as exc:
            raise InputError(f"{path}: invalid YAML ({exc})") from exc
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise InputError(
                f"{path}: expected a mapping of sections (model, data, ...), "
                f"got {type(raw).__name__}"
            )
    texts: dict[str, str] = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or "." not in key:
            raise InputError(f"override {item!r}: expected section.key=value")
        section, _, name = key.partition(".")
        if section not in _SECTIONS:
            raise InputError(
                f"override {item!r}: unknown section {section!r}; known: {sorted(_SECTIONS)}"
            )
        if raw.get(section) is None:
            raw[section] = {}
        if not isinstance(raw[section], dict):
            raise InputError(f"override {item!r}: {section!r} is not a section in {where}")
        field = _SECTIONS[section].model_fields.get(name)
        typed = field is not None and field.annotation is not Any
        raw[section][name] = value if typed else _scalar(value)
        texts[key] = f"{key}={value}"
    return build_config(raw, where, texts)
