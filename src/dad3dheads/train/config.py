"""Experiment configuration: frozen dataclasses per domain, YAML with dotted overrides.

``dad3d train --config configs/mobile.yaml trainer.max_epochs=5 optim.lr=3e-4``:
the YAML file is read, each ``key.sub=value`` override is applied, unknown keys
are errors, and the resolved config is saved next to every checkpoint.

Every value, from the file or an override, is read by its field's declared type:
a boolean is true/false, yes/no or 1/0; a number must parse (and be finite); an
optional field also takes null / none; a string field keeps an override's text
as written. Values outside a field's obvious range (``data.batch_size >= 1``,
``optim.lr > 0``, ...) are refused too, naming the key, the value, what was
expected and the file or override it came from.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import yaml

from ..errors import InputError
from ..model.config import REMOVED as MODEL_REMOVED
from ..model.config import ModelConfig, drop_removed
from .config_types import coerce, scalar

__all__ = [
    "DataConfig",
    "ExperimentConfig",
    "LossConfig",
    "ModelConfig",
    "OptimConfig",
    "TrainerConfig",
    "load_config",
    "real_files",
]


def real_files(text: str | None) -> list[str]:
    """The files of ``data.real_train`` / ``real_val``: one path, or several joined by commas."""
    return [p.strip() for p in (text or "").split(",") if p.strip()]


@dataclass(frozen=True)
class DataConfig:
    root: str = "data/synth"
    train_split: str = "train"
    val_split: str = "val"
    batch_size: int = 32
    num_workers: int = 2
    heatmap_sigma: float = 2.0
    cache: bool = False  # preprocess once into memory; augment whole batches (train/cache.py)
    aug_zoom: float = 0.1
    aug_shift: float = 0.05
    aug_color: float = 0.2
    # the share of training samples mirrored left/right, with all their targets
    # (train/augment.py flip_batch); 0: off
    aug_flip: float = 0.0
    # attribute-weighted sampling of the training split: a training sample whose
    # attribute oversample_attribute (in <split>.json) has a listed value is drawn
    # that many times as often (with replacement; unlisted values 1), e.g.
    # oversample: {atypical: 2.0}; empty: plain shuffling
    oversample_attribute: str = "pose"
    oversample: dict[str, float] = field(default_factory=dict)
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
    real_train: str | None = None
    real_val: str | None = None
    real_share: float = 0.25
    # the weight of the jaw line (points 0-16) of 2D samples: a 2D dataset draws it
    # on the silhouette, a head model's jaw points are fixed on the skin
    real_jaw_weight: float = 0.25
    real_flip: float = 0.5  # the share of 2D samples mirrored (with all targets)
    # the weight of the rotation loss on 2D samples, relative to a 3D sample's, against
    # the fitted pose (0: no pose term for them)
    real_pose_weight: float = 0.0


@dataclass(frozen=True)
class LossConfig:
    vertices_3d: float = 50.0
    landmarks: float = 1.0
    reprojection: float = 0.05
    heatmap: float = 1.0
    rotation: float = 0.0  # not in the paper: ||R_pred - R_gt||_F (losses.rotation_loss)
    # not in the paper: |yaw_pred - yaw_label| (radians) of 2D samples with a yaw label
    # alone (AFLW; a face past 90 degrees only where the prediction is short of 90)
    yaw: float = 0.0
    focal: float = 1.0  # model.rotation_frame=view only: L1 of the log focal length
    # model.anchor_head only: L1 of the anchor (translation units, [-1, 1] over the
    # crop) against the projected rotation centre; the translation is not moved by it
    anchor: float = 5.0
    # not in the paper: L1 (crop pixels) of the decoded mesh's 68 landmarks, the
    # points the NME scores (reprojection covers all head vertices evenly)
    mesh_landmarks: float = 0.0
    # squared excess of the raw shape / expression / jaw outputs beyond the head
    # model's valid ranges (model.bound_coefficients)
    bounds: float = 1.0
    heatmap_loss: str = "soft_iou"  # or "awing"
    smooth_reprojection: bool = False


@dataclass(frozen=True)
class OptimConfig:
    lr: float = 1e-3
    weight_decay: float = 0.0
    plateau_factor: float = 0.5
    plateau_patience: int = 2
    # "plateau" (the paper's ReduceLROnPlateau on val_loss) or "cosine": linear
    # warm-up for warmup_epochs, then cosine decay to min_lr_ratio * lr by the
    # last step (for a fixed budget: trainer.max_epochs must be the real length),
    # or "cosine_time": the same decay over trainer.max_time_minutes of wall
    # clock, so a slow or busy machine still anneals fully (max_epochs is then
    # only an upper bound)
    schedule: str = "plateau"
    warmup_epochs: float = 0.0
    min_lr_ratio: float = 0.01
    # > 0: validate, rank and ship an exponential moving average of the weights
    # with this decay (train/ema.py); 0: off
    ema_decay: float = 0.0


@dataclass(frozen=True)
class TrainerConfig:
    max_epochs: int = 10
    max_time_minutes: float | None = None
    accelerator: str = "auto"
    devices: Any = "auto"
    num_nodes: int = 1
    strategy: str = "auto"
    precision: str = "32-true"
    out_dir: str = "runs/mobile"
    seed: int = 0
    log_every_n_steps: int = 10
    # the validation figure best.ckpt is chosen by (lower is better): val_loss (the
    # synthetic split's), or e.g. val_real/nme51 with data.real_val
    monitor: str = "val_loss"


@dataclass(frozen=True)
class ExperimentConfig:
    name: str = "mobile"
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


#: per section, the settings removed in dad3dheads 0.2 (issue 25) with their off
#: values: the model's (:data:`dad3dheads.model.config.REMOVED`) and progressive
#: resizing (data.low_res_size / low_res_until: a 96 px first half lost more per step
#: than its speed returned, docs/experiments.md run 29). A checkpoint's or file's
#: config that holds one at its off value still builds; any other value is refused.
REMOVED: dict[str, dict[str, Any]] = {
    "model": MODEL_REMOVED,
    "data": {"low_res_size": 0, "low_res_until": 0.5},
}

_SECTIONS = {
    "model": ModelConfig,
    "data": DataConfig,
    "loss": LossConfig,
    "optim": OptimConfig,
    "trainer": TrainerConfig,
}


@dataclass(frozen=True)
class _Source:
    """Where a config's values came from, for the errors that name them (``where`` and
    ``overrides`` as :func:`_build` takes them)."""

    where: str
    overrides: dict[str, str]

    def origin(self, key: str) -> str:
        """The override that set ``key``, else the source."""
        return f"override {self.overrides[key]!r}" if key in self.overrides else self.where

    def fail(self, key: str, problem: str) -> NoReturn:
        """Refuse the value of ``key``: an ``InputError`` naming where it came from."""
        raise InputError(f"{self.origin(key)}: {key} {problem}")


def _build(
    raw: dict[str, Any], where: str, overrides: dict[str, str] | None = None
) -> ExperimentConfig:
    """The validated config of ``raw`` (a YAML file's mapping, with any overrides applied).

    ``where`` names the source in errors (the file, ``defaults``, ``checkpoint config``);
    ``overrides`` maps each ``section.key`` an override set to the override's text, so
    an error about that value names the override instead (its value is read from the
    text by the field's type)."""
    src = _Source(where, overrides or {})
    _check_section_names(raw, where)
    parts = {name: _build_section(name, cls, raw, src) for name, cls in _SECTIONS.items()}
    if not isinstance(raw.get("name", ""), str | int | float) or isinstance(raw.get("name"), bool):
        raise InputError(f"{where}: name must be a string, got {raw['name']!r}")
    cfg = ExperimentConfig(name=str(raw.get("name", "experiment")), **parts)
    _check_limits(cfg, src)
    _check_model(cfg, src)
    _check_data(cfg, src)
    _check_optim(cfg, src)
    return cfg


def _check_section_names(raw: Any, where: str) -> None:
    """Refuse a ``raw`` config that is not a mapping of known sections."""
    if not isinstance(raw, dict):
        raise InputError(
            f"{where}: expected a mapping of sections (model, data, ...), got {type(raw).__name__}"
        )
    unknown = set(raw) - {"name", *_SECTIONS}
    if unknown:
        raise InputError(f"{where}: unknown sections {sorted(unknown)}; known: {sorted(_SECTIONS)}")


def _build_section(name: str, cls: type, raw: dict[str, Any], src: _Source) -> Any:
    """Section ``name`` of ``raw`` as its dataclass ``cls``: a missing section is all
    defaults, removed settings at their off value are dropped (:data:`REMOVED`), unknown
    keys are refused and every value is read by its field's type."""
    values = raw.get(name)
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise InputError(
            f"{src.where}: section {name!r} must be a mapping, got {type(values).__name__}"
        )
    values = drop_removed(name, values, REMOVED.get(name, {}), src.origin)
    names = {f.name for f in dataclasses.fields(cls)}
    bad = set(values) - names
    if bad:
        raise InputError(
            f"{src.origin(f'{name}.{sorted(map(str, bad))[0]}')}: unknown keys "
            f"{sorted(map(str, bad))} in {name!r}; known: {sorted(names)}"
        )
    return cls(**coerce(cls, name, values, src.origin, src.overrides))


def _check_limits(cfg: ExperimentConfig, src: _Source) -> None:
    """Refuse a single value outside its range (:data:`_LIMITS`; ``None`` passes)."""
    for key, ok, expected in _LIMITS:
        section, _, field_name = key.partition(".")
        value = getattr(getattr(cfg, section), field_name)
        if value is not None and not ok(value):
            raise InputError(f"{src.origin(key)}: {key} must be {expected}, got {value!r}")


def _check_model(cfg: ExperimentConfig, src: _Source) -> None:
    """The model section's values that a range alone does not check."""
    m = cfg.model
    if m.image_size % 32:
        src.fail("model.image_size", "must be a multiple of 32")
    if m.rotation_frame not in ("camera", "view"):
        src.fail("model.rotation_frame", "must be 'camera' or 'view'")
    if m.anchor_head and m.rotation_frame != "view":
        src.fail(
            "model.anchor_head",
            "needs model.rotation_frame=view (only the viewing ray uses the anchor)",
        )
    hp = m.heatmap_prior
    if hp is not None and not (isinstance(hp, int | float) and 0 < hp < 1):
        src.fail("model.heatmap_prior", "must be a number in (0, 1) or null")
    if not 0.0 <= m.head_dropout < 1.0:
        src.fail("model.head_dropout", "must be in [0, 1)")
    if m.pool_grid < 1:
        src.fail("model.pool_grid", "must be an integer >= 1 (1: the mean)")


def _check_data(cfg: ExperimentConfig, src: _Source) -> None:
    """The data section's weights and shares, the real-photo settings together (and the
    monitor, which may name a real-photo metric)."""
    d = cfg.data
    if not isinstance(d.oversample, dict) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) and v > 0
        for v in d.oversample.values()
    ):
        src.fail(
            "data.oversample",
            f"must map attribute values to positive weights "
            f"(e.g. {{atypical: 2}}), got {d.oversample!r}",
        )
    if (d.real_train or d.real_val) and not d.cache:
        src.fail("data.real_train", "/ real_val need data.cache: true")
    if not 0.0 < d.real_share < 1.0:
        src.fail("data.real_share", "must be in (0, 1) (a share of each batch)")
    if d.real_train and not 1 <= round(d.real_share * d.batch_size) < d.batch_size:
        src.fail(
            "data.real_share",
            f"{d.real_share} of batch {d.batch_size} leaves no room for both kinds of sample",
        )
    for name in ("real_jaw_weight", "real_flip"):
        if not 0.0 <= getattr(d, name) <= 1.0:
            src.fail(f"data.{name}", "must be in [0, 1]")
    if d.real_pose_weight < 0:
        src.fail("data.real_pose_weight", "must be >= 0")
    prefix = cfg.trainer.monitor.partition("/")[0]
    if prefix.startswith("val_real"):
        k = int(prefix[len("val_real") :] or 1) if prefix[len("val_real") :].isdigit() else 0
        if not 1 <= k <= len(real_files(d.real_val)):
            src.fail(
                "trainer.monitor",
                f"{cfg.trainer.monitor!r} needs data.real_val with at least {max(k, 1)} file(s)",
            )
    if not 0.0 <= d.aug_flip <= 1.0:
        src.fail("data.aug_flip", "must be in [0, 1] (a share of the samples)")


def _check_optim(cfg: ExperimentConfig, src: _Source) -> None:
    """The learning rate, the schedule's name and what it needs, the moving average."""
    o = cfg.optim
    if o.lr <= 0:
        src.fail("optim.lr", "must be positive")
    if o.schedule not in ("plateau", "cosine", "cosine_time"):
        src.fail("optim.schedule", "must be 'plateau', 'cosine' or 'cosine_time'")
    if not 0.0 <= o.ema_decay < 1.0:
        src.fail("optim.ema_decay", "must be in [0, 1) (0: off)")
    if o.schedule == "cosine_time" and not cfg.trainer.max_time_minutes:
        src.fail(
            "optim.schedule", "cosine_time decays over trainer.max_time_minutes, which is not set"
        )


def _between(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> Any:
    def ok(v: float) -> bool:
        return (lo < v if lo_open else lo <= v) and (v < hi if hi_open else v <= hi)

    return ok


#: ranges of single values (``key``, test, what it must be); the checks of several
#: values together follow in :func:`_check_model`, :func:`_check_data` and
#: :func:`_check_optim`
_LIMITS: tuple[tuple[str, Any, str], ...] = (
    ("model.image_size", lambda v: v >= 32, "a multiple of 32, >= 32"),
    ("model.feature_size", lambda v: v >= 1, ">= 1"),
    ("model.bifpn_blocks", lambda v: v >= 0, ">= 0"),
    ("model.num_shape", lambda v: v is None or v >= 0, ">= 0, or null for all"),
    ("model.num_expression", lambda v: v is None or v >= 0, ">= 0, or null for all"),
    ("data.batch_size", lambda v: v >= 1, ">= 1"),
    ("data.num_workers", lambda v: v >= 0, ">= 0"),
    ("data.heatmap_sigma", lambda v: v > 0, "> 0"),
    ("data.aug_zoom", lambda v: v >= 0, ">= 0"),
    ("data.aug_shift", lambda v: v >= 0, ">= 0"),
    ("data.aug_color", lambda v: v >= 0, ">= 0"),
    *(
        (f"loss.{f.name}", lambda v: v >= 0, ">= 0 (a loss weight; 0: off)")
        for f in dataclasses.fields(LossConfig)
        if f.type in ("float", float)
    ),
    ("loss.heatmap_loss", lambda v: v in ("soft_iou", "awing"), "'soft_iou' or 'awing'"),
    ("optim.lr", lambda v: v > 0, "> 0"),
    ("optim.weight_decay", lambda v: v >= 0, ">= 0"),
    ("optim.plateau_factor", _between(0, 1, lo_open=True, hi_open=True), "in (0, 1)"),
    ("optim.plateau_patience", lambda v: v >= 0, ">= 0"),
    ("optim.warmup_epochs", lambda v: v >= 0, ">= 0"),
    ("optim.min_lr_ratio", _between(0, 1), "in [0, 1]"),
    ("trainer.max_epochs", lambda v: v >= 1, ">= 1"),
    ("trainer.max_time_minutes", lambda v: v > 0, "> 0 or null (no limit)"),
    ("trainer.num_nodes", lambda v: v >= 1, ">= 1"),
    ("trainer.log_every_n_steps", lambda v: v >= 1, ">= 1"),
    ("trainer.seed", _between(0, 2**32 - 1), f"in [0, {2**32 - 1}]"),
)


def load_config(path: str | Path | None, overrides: Sequence[str] = ()) -> ExperimentConfig:
    """Read a YAML config (or the defaults), apply ``section.key=value`` overrides, validate.

    Every value is checked against its field's type (an ``InputError`` names the key, the
    value, the type expected, and the config file or the override it came from)."""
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
        raw[section][name] = scalar(value)
        texts[key] = f"{key}={value}"
    return _build(raw, where, texts)
