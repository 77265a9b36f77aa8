"""``dad3d synth``: whole synthetic datasets in the published layout, in parallel."""

from __future__ import annotations

import logging
import multiprocessing as mp
import signal
import sys
from dataclasses import dataclass
from numbers import Integral
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..data.format import SPLITS, Record
from ..data.writer import StagedSplits, write_sample
from ..defaults import MAX_ANTIALIAS, MAX_RENDER_SIDE, MAX_SIZE, MIN_SIZE
from ..errors import InputError
from ..extras import require
from ..headmodel import HeadAssets, HeadModelLayer, assets_from_model, load_head_model
from .compose import HeadModelBundle, compose
from .scene import STYLES, sample_scene

log = logging.getLogger(__name__)

__all__ = [
    "MAX_ANTIALIAS",
    "MAX_RENDER_SIDE",
    "MAX_SIZE",
    "MIN_SIZE",
    "SynthConfig",
    "make_bundle",
    "model_info",
    "synthesize",
]


def _whole(value: Any) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


@dataclass(frozen=True)
class SynthConfig:
    """What one sample looks like; ``ValueError`` for a value out of range."""

    head_model: str = "open"
    assets_dir: str | None = None
    width: int = 384
    height: int = 384
    seed: int = 0
    antialias: int = 2
    style: str = "classic"  # synth.scene.STYLES

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not _whole(value) or not MIN_SIZE <= value <= MAX_SIZE:
                raise InputError(
                    f"SynthConfig.{name} must be a whole number of pixels in "
                    f"[{MIN_SIZE}, {MAX_SIZE}], got {value!r}"
                )
        if not _whole(self.antialias) or not 1 <= self.antialias <= MAX_ANTIALIAS:
            raise InputError(
                f"SynthConfig.antialias must be a whole number in [1, {MAX_ANTIALIAS}], "
                f"got {self.antialias!r}"
            )
        side = max(self.width, self.height) * self.antialias
        if side > MAX_RENDER_SIDE:
            raise InputError(
                f"SynthConfig: {self.width}x{self.height} with antialias {self.antialias} "
                f"renders {side} px a side, at most {MAX_RENDER_SIDE}: lower the size or the "
                "antialias"
            )
        if not _whole(self.seed) or self.seed < 0:
            raise InputError(f"SynthConfig.seed must be a whole number >= 0, got {self.seed!r}")
        if self.style not in STYLES:
            raise InputError(f"SynthConfig.style must be one of {STYLES}, got {self.style!r}")
        if not isinstance(self.head_model, str | Path) or not str(self.head_model):
            raise InputError(
                "SynthConfig.head_model must be open, flame:PATH or npz:PATH, got "
                f"{self.head_model!r}"
            )


def _assets(data: Any, assets_dir: str | None) -> HeadAssets:
    if assets_dir is not None:
        a = HeadAssets.from_directory(assets_dir)
        a.check_model(data.num_vertices, data.name)
        return a
    return assets_from_model(data)


def make_bundle(cfg: SynthConfig) -> tuple[HeadModelBundle, dict[str, Any], HeadAssets]:
    """The head model prepared for composing, its sampling info, and its assets."""
    from ..openhead.appearance import vertex_colors

    data = load_head_model(cfg.head_model)
    assets = _assets(data, cfg.assets_dir)
    layer = HeadModelLayer(data, dtype=torch.float64)
    sets = assets.vertex_sets
    head = sets.get("head", np.arange(data.num_vertices))
    face = sets.get("face", head)
    in_face = np.zeros(data.num_vertices, bool)
    in_face[face] = True
    face_tris = in_face[data.faces].all(1)
    v = data.v_template
    has_appearance = "appearance:lips" in data.extras
    if has_appearance:

        def colors(tone: np.ndarray, seed: int) -> np.ndarray:
            return vertex_colors(data, tone=tone, seed=seed)
    else:

        def colors(tone: np.ndarray, seed: int) -> np.ndarray:
            return np.broadcast_to(tone, (data.num_vertices, 3)).copy()

    lo, hi = v[head].min(0), v[head].max(0)
    dressing = appearance = None
    if cfg.style == "portrait" and has_appearance:
        from functools import partial

        from ..openhead.appearance import brow_distance
        from .dressing import DressingModel

        dressing = DressingModel.from_head_model(data, assets)
        appearance = partial(_appearance, data, brow_distance(data))
    elif cfg.style == "portrait":
        log.warning("%s has no appearance masks: portraits without hair or clothing", data.name)
    bundle = HeadModelBundle(
        layer=layer,
        faces=data.faces,
        bbox_vertices=head,
        face_triangles=face_tris,
        colors=colors,
        head_height_m=float(hi[1] - lo[1]),
        centre=(lo + hi) / 2,
        dressing=dressing,
        appearance=appearance,
    )
    return bundle, model_info(data), assets


def _appearance(
    data: Any, brow_dist: np.ndarray, tone: np.ndarray, seed: int, **kw: Any
) -> np.ndarray:
    from ..openhead.appearance import vertex_colors

    return vertex_colors(data, tone=tone, seed=seed, brow_dist=brow_dist, **kw)


def model_info(data: Any) -> dict[str, Any]:
    """What the scene sampler needs to know about a head model."""
    from ..openhead import AGE_GROUPS, GENDERS, sample_identity
    from ..openhead.appearance import SKIN_TONES

    names = list(data.metadata.get("expression_names", []))
    if "identity_group_means" in data.extras:

        def identity(rng: np.random.Generator) -> tuple[np.ndarray, str | None, str]:
            age = str(rng.choice(AGE_GROUPS))
            gender = str(rng.choice(GENDERS))
            return sample_identity(data, age, gender, 1, rng)[0], age, gender
    else:  # e.g. FLAME: Gaussian identities, no age / gender labels

        def identity(rng: np.random.Generator) -> tuple[np.ndarray, str | None, str]:
            return rng.normal(0, 0.8, data.num_shape), None, "undefined"

    return {
        "num_shape": data.num_shape,
        "num_expression": data.num_expression,
        "expression_names": names,
        "jaw_open_angle": float(data.metadata.get("jaw_open_angle_rad", 0.35)),
        "identity": identity,
        "skin_tones": SKIN_TONES,
    }


_WORKER: dict[str, Any] = {}


def _init_pool_worker(cfg: SynthConfig, dataset_dir: Path) -> None:
    torch.set_num_threads(1)  # one process per core
    # Ctrl-C reaches the whole process group: the parent stops the pool (and discards
    # the partial output); a worker has nothing to clean up
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _init_worker(cfg, dataset_dir)


def _init_worker(cfg: SynthConfig, dataset_dir: Path) -> None:
    bundle, info, _ = make_bundle(cfg)
    _WORKER.update(cfg=cfg, bundle=bundle, info=info, dir=dataset_dir)


def _make_one(job: tuple[str, int]) -> Record:
    split, index = job
    cfg: SynthConfig = _WORKER["cfg"]
    scene = sample_scene(cfg.seed, split, index, model_info=_WORKER["info"], style=cfg.style)
    res = compose(scene, _WORKER["bundle"], cfg.width, cfg.height, antialias=cfg.antialias)
    item_id = f"{split}_{cfg.seed:04d}_{index:06d}"
    return write_sample(
        _WORKER["dir"], split, item_id, res.image, res.annotation, res.bbox, res.attributes
    )


def _check_run(counts: dict[str, int], workers: int) -> list[str]:
    """The splits to write; ``ValueError`` for a bad count or worker number."""
    for split, n in counts.items():
        if split not in SPLITS:
            raise InputError(f"split must be one of {SPLITS}, got {split!r}")
        if not _whole(n) or n < 0:
            raise InputError(f"the count of {split} samples must be a whole number >= 0, got {n!r}")
    if not _whole(workers) or workers < 1:
        raise InputError(f"workers must be a whole number >= 1, got {workers!r}")
    return [s for s, n in counts.items() if n > 0]


def synthesize(
    out: str | Path,
    counts: dict[str, int],
    cfg: SynthConfig,
    *,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
) -> dict[str, Path]:
    """Write ``counts[split]`` samples per split under ``out``; return the split files.

    Every argument, the head model and the existing splits are checked before anything is
    written. The samples are written to a partial folder inside the dataset and each
    split replaces its old version whole, once complete (:class:`~dad3dheads.data.writer.
    StagedSplits`): an interrupted or failed run leaves the dataset as it was, and its
    other splits are never touched. The progress bar goes to stderr. Needs the
    ``[synth]`` extra (scikit-image's photos are among the backgrounds).
    """
    require("synth", "dad3dheads.synth.synthesize")
    splits = _check_run(counts, workers)
    if not splits:
        return {}
    staged = StagedSplits(out, splits, overwrite=overwrite)
    # the head model (and assets) load before anything is written: a wrong one writes nothing
    if workers <= 1:
        _init_worker(cfg, staged.dir)
    else:
        _assets(load_head_model(cfg.head_model), cfg.assets_dir)
    jobs = [(s, i) for s in splits for i in range(counts[s])]
    records: dict[str, list[Record]] = {s: [] for s in splits}
    with staged:
        bar = None
        if progress:
            from tqdm import tqdm

            # on stderr, and only when it is a terminal (no \r lines in logs)
            bar = tqdm(total=len(jobs), desc="synth", unit="img", file=sys.stderr, disable=None)
        try:
            if workers <= 1:
                for rec in map(_make_one, jobs):
                    records[rec.item_id.split("_")[0]].append(rec)
                    if bar:
                        bar.update()
            else:
                ctx = mp.get_context("fork")
                with ctx.Pool(
                    workers, initializer=_init_pool_worker, initargs=(cfg, staged.dir)
                ) as pool:
                    for rec in pool.imap(_make_one, jobs, chunksize=4):
                        records[rec.item_id.split("_")[0]].append(rec)
                        if bar:
                            bar.update()
        finally:
            if bar:
                bar.close()
        return staged.commit(records)
