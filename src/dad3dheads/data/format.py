"""The DAD-3DHeads on-disk format: read it exactly as published, write it atomically.

Layout (``docs/conventions.md``; the published dataset)::

    ROOT/DAD-3DHeadsDataset/
      train/ images/<ID>.png   annotations/<ID>.json   train.json
      val/   images/<ID>.png   annotations/<ID>.json   val.json
      test/  images/<ID>.png                           test.json   (no public GT)

``<split>.json`` is a list of records ``{item_id, annotation_path, img_path,
bbox: [x, y, w, h], attributes}`` with both paths relative to the
``DAD-3DHeadsDataset`` folder. An annotation is ``{vertices (V x 3, model
space), model_view_matrix (4 x 4), projection_matrix (4 x 4)}``.

Attribute values: strings for ``quality``, ``gender``, ``age`` and ``pose``;
JSON booleans for ``expression``, ``occlusions`` and ``standard light`` (the
key has a space). The reader also accepts the strings ``"true"`` /
``"false"`` for the booleans.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

import numpy as np

from ..defaults import DATASET_DIR, SPLITS
from ..errors import InputError

# the atomic writers live in dad3dheads.io; re-exported here for older imports
from ..io import atomic_write_bytes, atomic_write_json

__all__ = [
    "ATTRIBUTES",
    "DATASET_DIR",
    "SPLITS",
    "Annotation",
    "DatasetFormatError",
    "Record",
    "atomic_write_bytes",
    "atomic_write_json",
    "iter_samples",
    "normalise_attributes",
    "read_annotation",
    "read_split",
    "resolve_root",
    "split_file",
]

ATTRIBUTES: dict[str, tuple[Any, ...]] = {
    "quality": ("hq", "lq"),
    "gender": ("female", "male", "undefined"),
    "expression": (True, False),
    "age": ("child", "young", "middle_aged", "senior"),
    "occlusions": (True, False),
    "pose": ("front", "sided", "atypical"),
    "standard light": (True, False),
}


class DatasetFormatError(InputError):
    """A dataset file is missing or does not follow the published format."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


@dataclass(frozen=True)
class Record:
    """One entry of ``<split>.json``."""

    item_id: str
    img_path: str
    bbox: tuple[float, float, float, float]
    annotation_path: str | None = None
    attributes: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"item_id": self.item_id}
        if self.annotation_path is not None:
            out["annotation_path"] = self.annotation_path
        out["img_path"] = self.img_path
        out["bbox"] = [float(v) for v in self.bbox]
        if self.attributes is not None:
            out["attributes"] = dict(self.attributes)
        return out


@dataclass(frozen=True, eq=False)
class Annotation:
    """One ``annotations/<ID>.json``: model-space vertices and the two matrices."""

    vertices: np.ndarray  # (V, 3)
    model_view: np.ndarray  # (4, 4)
    projection: np.ndarray  # (4, 4)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "vertices": np.asarray(self.vertices, np.float64).round(7).tolist(),
            "model_view_matrix": np.asarray(self.model_view, np.float64).tolist(),
            "projection_matrix": np.asarray(self.projection, np.float64).tolist(),
            **self.extra,
        }


def resolve_root(root: str | Path) -> Path:
    """Accept ``ROOT`` or ``ROOT/DAD-3DHeadsDataset``; return the latter."""
    root = Path(root)
    if root.name == DATASET_DIR and root.is_dir():
        return root
    if (root / DATASET_DIR).is_dir():
        return root / DATASET_DIR
    raise DatasetFormatError(
        root, f"not a DAD-3DHeads dataset: expected a folder '{DATASET_DIR}' in it (or to be it)"
    )


def split_file(dataset_dir: Path, split: str) -> Path:
    return dataset_dir / split / f"{split}.json"


def normalise_attributes(raw: Any, where: str | Path) -> tuple[dict[str, Any], list[str]]:
    """Attributes with booleans as bools; problems (unknown key / value) as messages."""
    problems: list[str] = []
    if not isinstance(raw, dict):
        return {}, [f"attributes must be an object, got {type(raw).__name__}"]
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in ATTRIBUTES:
            problems.append(f"unknown attribute {key!r} (known: {', '.join(ATTRIBUTES)})")
            continue
        allowed = ATTRIBUTES[key]
        if True in allowed and isinstance(value, str) and value.lower() in ("true", "false"):
            value = value.lower() == "true"
        if isinstance(value, bool) != (True in allowed) or value not in allowed:
            problems.append(f"attribute {key!r} has value {value!r}; allowed: {list(allowed)}")
            continue
        out[key] = value
    return out, problems


def _stays_inside(relative: str) -> bool:
    """Whether a split file's path names a file inside the dataset folder, read as
    written: not absolute (POSIX or Windows style), no ``..`` part. Links inside the
    folder may point elsewhere (``tools/merge_datasets.py`` joins sets by links)."""
    if not relative or "\x00" in relative:
        return False
    posix, windows = PurePosixPath(relative), PureWindowsPath(relative)
    if posix.is_absolute() or windows.is_absolute() or windows.drive or relative.startswith("\\"):
        return False
    return ".." not in posix.parts and ".." not in windows.parts


def _parse_record(raw: Any, index: int, path: Path) -> Record:
    if not isinstance(raw, dict):
        raise DatasetFormatError(path, f"record {index} is not an object")
    for key in ("item_id", "img_path", "bbox"):
        if key not in raw:
            raise DatasetFormatError(path, f"record {index} has no {key!r}")
    bbox = raw["bbox"]
    if (
        not isinstance(bbox, list)
        or len(bbox) != 4
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in bbox)
    ):
        raise DatasetFormatError(path, f"record {raw['item_id']!r}: bbox must be [x, y, w, h]")
    for key in ("img_path", "annotation_path"):
        value = raw.get(key)
        if key == "annotation_path" and value is None:
            continue
        if not isinstance(value, str) or not _stays_inside(value):
            raise DatasetFormatError(
                path,
                f"record {raw['item_id']!r}: {key} {value!r} must be a relative path inside "
                "the dataset folder (no absolute path, no '..')",
            )
    attributes = None
    if raw.get("attributes") is not None:
        attributes, problems = normalise_attributes(raw["attributes"], path)
        if problems:
            raise DatasetFormatError(path, f"record {raw['item_id']!r}: {problems[0]}")
    return Record(
        item_id=str(raw["item_id"]),
        img_path=str(raw["img_path"]),
        bbox=tuple(float(v) for v in bbox),  # type: ignore[arg-type]
        annotation_path=raw.get("annotation_path"),
        attributes=attributes,
    )


def _load_json(path: Path) -> Any:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise DatasetFormatError(path, "file not found") from None
    except OSError as exc:
        raise DatasetFormatError(path, f"cannot read ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise DatasetFormatError(
            path,
            f"expected JSON as UTF-8 text, got byte 0x{exc.object[exc.start]:02x} "
            f"at offset {exc.start}",
        ) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetFormatError(path, f"invalid or truncated JSON ({exc})") from exc


def read_split(root: str | Path, split: str) -> list[Record]:
    """The records of ``<split>.json`` (annotations are not read)."""
    if split not in SPLITS:
        raise InputError(f"split must be one of {SPLITS}, got {split!r}")
    path = split_file(resolve_root(root), split)
    raw = _load_json(path)
    if not isinstance(raw, list):
        raise DatasetFormatError(path, "expected a JSON list of records")
    return [_parse_record(r, i, path) for i, r in enumerate(raw)]


def _matrix(raw: dict[str, Any], key: str, shape: tuple[int, ...], path: Path) -> np.ndarray:
    if key not in raw:
        raise DatasetFormatError(path, f"missing {key!r}")
    try:
        arr = np.asarray(raw[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise DatasetFormatError(path, f"{key!r} is not a numeric array") from None
    if arr.ndim != len(shape) or any(
        w is not None and s != w for s, w in zip(arr.shape, shape, strict=True)
    ):
        want = "x".join("V" if w is None else str(w) for w in shape)
        raise DatasetFormatError(path, f"{key!r} must be {want}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise DatasetFormatError(path, f"{key!r} contains non-finite numbers (NaN or inf)")
    return arr


def read_annotation(path: str | Path, num_vertices: int | None = None) -> Annotation:
    """Read and validate one annotation file."""
    path = Path(path)
    raw = _load_json(path)
    if not isinstance(raw, dict):
        raise DatasetFormatError(path, "expected a JSON object")
    vertices = _matrix(raw, "vertices", (None, 3), path)  # type: ignore[arg-type]
    if num_vertices is not None and len(vertices) != num_vertices:
        raise DatasetFormatError(
            path, f"{len(vertices)} vertices, the head model has {num_vertices}"
        )
    return Annotation(
        vertices=vertices,
        model_view=_matrix(raw, "model_view_matrix", (4, 4), path),
        projection=_matrix(raw, "projection_matrix", (4, 4), path),
    )


def iter_samples(
    root: str | Path, split: str, num_vertices: int | None = None
) -> Iterator[tuple[Record, Annotation | None]]:
    """Stream ``(record, annotation)`` pairs; annotations are read one at a time."""
    dataset_dir = resolve_root(root)
    for record in read_split(dataset_dir, split):
        ann = None
        if record.annotation_path is not None:
            ann = read_annotation(dataset_dir / record.annotation_path, num_vertices)
        yield record, ann
