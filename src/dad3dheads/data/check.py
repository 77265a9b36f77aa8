"""``dad3d dataset check``: every problem of a dataset, each with its file."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .format import (
    SPLITS,
    DatasetFormatError,
    _stays_inside,
    normalise_attributes,
    resolve_root,
    split_file,
)

__all__ = ["Problem", "check_dataset"]

#: how far (pixels) a bbox may reach outside its image before it is reported
BBOX_TOLERANCE_PX = 1.0


@dataclass(frozen=True)
class Problem:
    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def _image_size(path: Path) -> tuple[int, int] | str:
    from PIL import Image, UnidentifiedImageError

    if not path.is_file():
        return "image file not found"
    try:
        with Image.open(path) as im:
            im.load()  # decode fully: catches truncated files
            return im.size
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        return f"unreadable image ({exc})"


def _check_annotation(path: Path, num_vertices: int | None) -> list[str]:
    if not path.is_file():
        return ["annotation file not found"]
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        return [f"invalid or truncated JSON ({exc})"]
    except (OSError, UnicodeDecodeError) as exc:
        return [f"unreadable ({exc})"]
    if not isinstance(raw, dict):
        return ["expected a JSON object"]
    problems = []
    shapes = {"vertices": (None, 3), "model_view_matrix": (4, 4), "projection_matrix": (4, 4)}
    for key, shape in shapes.items():
        if key not in raw:
            problems.append(f"missing {key!r}")
            continue
        try:
            arr = np.asarray(raw[key], dtype=np.float64)
        except (TypeError, ValueError):
            problems.append(f"{key!r} is not a numeric array")
            continue
        if (
            arr.ndim != 2
            or (shape[0] is not None and arr.shape[0] != shape[0])
            or arr.shape[1] != shape[1]
        ):
            want = "x".join("V" if s is None else str(s) for s in shape)
            problems.append(f"{key!r} must be {want}, got shape {arr.shape}")
            continue
        if not np.isfinite(arr).all():
            problems.append(f"{key!r} contains non-finite numbers (NaN or inf)")
        if key == "vertices" and num_vertices is not None and arr.shape[0] != num_vertices:
            problems.append(f"{arr.shape[0]} vertices, the head model has {num_vertices}")
    return problems


def check_dataset(
    root: str | Path, splits: list[str] | None = None, num_vertices: int | None = None
) -> tuple[list[Problem], dict[str, int]]:
    """Check splits of a dataset. Returns (problems, samples checked per split)."""
    try:
        dataset_dir = resolve_root(root)
    except DatasetFormatError as exc:
        return [Problem(str(exc.path), exc.problem)], {}
    if splits is None:
        splits = [s for s in SPLITS if split_file(dataset_dir, s).exists()]
        if not splits:
            return [
                Problem(str(dataset_dir), "no split file (train.json / val.json / test.json)")
            ], {}
    problems: list[Problem] = []
    counts: dict[str, int] = {}
    for split in splits:
        path = split_file(dataset_dir, split)
        try:
            raw = json.loads(path.read_text())
        except FileNotFoundError:
            problems.append(Problem(str(path), "split file not found"))
            continue
        except json.JSONDecodeError as exc:
            problems.append(Problem(str(path), f"invalid or truncated JSON ({exc})"))
            continue
        if not isinstance(raw, list):
            problems.append(Problem(str(path), "expected a JSON list of records"))
            continue
        seen: set[str] = set()
        counts[split] = len(raw)
        for i, rec in enumerate(raw):
            where = f"{path} [record {i}]"
            if not isinstance(rec, dict):
                problems.append(Problem(where, "record is not an object"))
                continue
            missing = [k for k in ("item_id", "img_path", "bbox") if k not in rec]
            if missing:
                problems.append(Problem(where, f"missing keys {missing}"))
                continue
            item = str(rec["item_id"])
            where = f"{path} [{item}]"
            if item in seen:
                problems.append(Problem(where, "duplicate item_id"))
            seen.add(item)
            outside = {
                key: rec[key]
                for key in ("img_path", "annotation_path")
                if rec.get(key) is not None
                and not (isinstance(rec[key], str) and _stays_inside(rec[key]))
            }
            for key, value in outside.items():
                problems.append(
                    Problem(
                        where,
                        f"{key} {value!r} must be a relative path inside the dataset folder "
                        "(no absolute path, no '..'); not read",
                    )
                )
            if "img_path" in outside:
                size: tuple[int, int] | str = "not read"
            else:
                img_path = dataset_dir / rec["img_path"]
                size = _image_size(img_path)
                if isinstance(size, str):
                    problems.append(Problem(str(img_path), size))
            bbox = rec["bbox"]
            ok_bbox = (
                isinstance(bbox, list)
                and len(bbox) == 4
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in bbox)
                and all(np.isfinite(bbox))
                and bbox[2] > 0
                and bbox[3] > 0
            )
            if not ok_bbox:
                problems.append(
                    Problem(where, f"bbox must be [x, y, w, h] with w, h > 0, got {bbox}")
                )
            elif not isinstance(size, str) and "img_path" not in outside:
                W, H = size
                x, y, w, h = bbox
                t = BBOX_TOLERANCE_PX
                if x < -t or y < -t or x + w > W + t or y + h > H + t:
                    problems.append(
                        Problem(
                            where, f"bbox {bbox} lies outside the {W}x{H} image {rec['img_path']}"
                        )
                    )
            if rec.get("attributes") is not None:
                _, attr_problems = normalise_attributes(rec["attributes"], where)
                problems += [Problem(where, m) for m in attr_problems]
            ann = rec.get("annotation_path")
            if ann is None:
                if split != "test":
                    problems.append(Problem(where, "no annotation_path (only test may lack GT)"))
                continue
            if "annotation_path" in outside:
                continue
            ann_path = dataset_dir / ann
            problems += [
                Problem(str(ann_path), m) for m in _check_annotation(ann_path, num_vertices)
            ]
    return problems, counts
