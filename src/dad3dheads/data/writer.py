"""Writing datasets in the published layout, atomically, one sample at a time."""

from __future__ import annotations

import io
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .format import (
    DATASET_DIR,
    SPLITS,
    Annotation,
    DatasetFormatError,
    Record,
    atomic_write_bytes,
    atomic_write_json,
    normalise_attributes,
    split_file,
)

__all__ = ["encode_png", "prepare_dataset_dir", "write_sample", "write_split"]


def encode_png(image: np.ndarray) -> bytes:
    """``(H, W, 3)`` uint8 RGB to PNG bytes."""
    from PIL import Image

    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=3)
    return buf.getvalue()


def prepare_dataset_dir(root: str | Path, splits: Iterable[str], overwrite: bool = False) -> Path:
    """``ROOT/DAD-3DHeadsDataset``, refusing to overwrite existing split files."""
    root = Path(root)
    dataset_dir = root if root.name == DATASET_DIR else root / DATASET_DIR
    for split in splits:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        existing = split_file(dataset_dir, split)
        if existing.exists() and not overwrite:
            raise DatasetFormatError(
                existing, "already exists; refusing to overwrite a dataset (pass --overwrite)"
            )
    dataset_dir.mkdir(parents=True, exist_ok=True)
    return dataset_dir


def write_sample(
    dataset_dir: Path,
    split: str,
    item_id: str,
    image: np.ndarray,
    annotation: Annotation | None,
    bbox: tuple[float, float, float, float],
    attributes: dict[str, Any] | None,
) -> Record:
    """Write ``images/<ID>.png`` and ``annotations/<ID>.json``; return the record."""
    if attributes is not None:
        _, problems = normalise_attributes(attributes, item_id)
        if problems:
            raise ValueError(f"{item_id}: {problems[0]}")
    img_rel = f"{split}/images/{item_id}.png"
    atomic_write_bytes(dataset_dir / img_rel, encode_png(image))
    ann_rel = None
    if annotation is not None:
        ann_rel = f"{split}/annotations/{item_id}.json"
        atomic_write_json(dataset_dir / ann_rel, annotation.to_json())
    return Record(
        item_id=item_id,
        img_path=img_rel,
        bbox=tuple(float(v) for v in bbox),  # type: ignore[arg-type]
        annotation_path=ann_rel,
        attributes=attributes,
    )


def write_split(dataset_dir: Path, split: str, records: list[Record]) -> Path:
    """Write ``<split>/<split>.json`` atomically (last, after every sample is on disk)."""
    ids = [r.item_id for r in records]
    if len(set(ids)) != len(ids):
        raise ValueError(f"duplicate item ids in split {split!r}")
    path = split_file(dataset_dir, split)
    atomic_write_json(path, [r.to_json() for r in records])
    return path
