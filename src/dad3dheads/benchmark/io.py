"""Ground-truth and submission files: the published JSON forms and compact ``.npz`` forms.

* GT (published): a JSON list of ``{id, bbox, vertices, model_view_matrix,
  projection_matrix, image_height[, attributes]}``.
* Submission (published): a JSON object ``{item_id: {"68_landmarks_2d": 68x2,
  "N_landmarks_3d": Nx3, "7_landmarks_3d": 7x3, "rotation_matrix": 3x3}}``,
  original-image pixels for 2D.
* ``.npz`` forms with the same fields, stacked: GT ``id, bbox, vertices,
  model_view_matrix, projection_matrix, image_height[, attributes_json]``;
  submission ``id, 68_landmarks_2d, N_landmarks_3d, 7_landmarks_3d,
  rotation_matrix``. They load in seconds instead of a minute.

Every malformed entry is reported with its id and field; nothing is skipped
silently. An id appears once in a file: a repeated one (in the GT, or a
submission key that a JSON object repeats, which parsers would keep the last
of silently) is an error naming the file and the ids. Numbers must be finite
and within ``MAX_COORDINATE``. The reading and checks both kinds of file share
(and :class:`SubmissionError`) are :mod:`dad3dheads.benchmark.filechecks`'.
"""

from __future__ import annotations

import json
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..io import NPY_ERRORS
from .filechecks import (
    MAX_COORDINATE,
    SubmissionError,
    as_float64,
    check_values,
    gc_paused,
    numeric_array,
    parse_json_bytes,
    read_bytes,
    refuse_duplicate_ids,
    refuse_ragged,
    refuse_repeated_keys,
)

__all__ = [
    "MAX_COORDINATE",
    "PRED_FIELDS",
    "GroundTruth",
    "Prediction",
    "SubmissionError",
    "ground_truth_from_entries",
    "load_ground_truth",
    "load_submission",
    "save_ground_truth_npz",
    "save_submission_npz",
    "validate_prediction",
]

PRED_FIELDS = {
    "68_landmarks_2d": (68, 2),
    "N_landmarks_3d": (None, 3),
    "7_landmarks_3d": (7, 3),
    "rotation_matrix": (3, 3),
}

#: the 7 keypoints must spread at least this much relative to their magnitude:
#: Chamfer aligns the vertices by them, and coincident points fix no scale
_MIN_KEYPOINT_SPREAD = 1e-9


@dataclass
class GroundTruth:
    id: str
    bbox: np.ndarray  # (4,)
    vertices: np.ndarray  # (V, 3) model space
    model_view: np.ndarray  # (4, 4)
    projection: np.ndarray  # (4, 4)
    image_height: float
    attributes: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        """The published GT-file entry."""
        out: dict[str, Any] = {
            "id": self.id,
            "bbox": np.asarray(self.bbox).tolist(),
            "vertices": np.asarray(self.vertices).tolist(),
            "model_view_matrix": np.asarray(self.model_view).tolist(),
            "projection_matrix": np.asarray(self.projection).tolist(),
            "image_height": self.image_height,
        }
        if self.attributes is not None:
            out["attributes"] = self.attributes
        return out


@dataclass
class Prediction:
    landmarks_2d: np.ndarray  # (68, 2)
    vertices: np.ndarray  # (N, 3)
    keypoints_7: np.ndarray  # (7, 3)
    rotation: np.ndarray  # (3, 3)


def validate_prediction(entry: Any, item_id: str, source: str = "submission") -> Prediction:
    """A :class:`Prediction` from a submission entry, or a :class:`SubmissionError`."""
    if not isinstance(entry, dict):
        raise SubmissionError(f"{source} [{item_id}]: expected an object with {list(PRED_FIELDS)}")
    arrays = {}
    for key, shape in PRED_FIELDS.items():
        if key not in entry:
            raise SubmissionError(f"{source} [{item_id}] {key}: missing")
        arrays[key] = numeric_array(entry[key], shape, f"{source} [{item_id}] {key}")
    R = arrays["rotation_matrix"]
    err = np.abs(R @ R.T - np.eye(3)).max()
    det = np.linalg.det(R)
    if err > 1e-3 or det < 0:
        raise SubmissionError(
            f"{source} [{item_id}] rotation_matrix: not a rotation "
            f"(|R R^T - I| = {err:.2g}, det = {det:.3f})"
        )
    kp = arrays["7_landmarks_3d"]
    spread = float(np.sqrt(((kp - kp.mean(0)) ** 2).sum(1).mean()))
    if not spread > _MIN_KEYPOINT_SPREAD * max(1.0, float(np.abs(kp).max())):
        raise SubmissionError(
            f"{source} [{item_id}] 7_landmarks_3d: the 7 keypoints coincide (spread "
            f"{spread:.3g}); expected distinct points, Chamfer aligns the vertices by them"
        )
    return Prediction(
        arrays["68_landmarks_2d"], arrays["N_landmarks_3d"], arrays["7_landmarks_3d"], R
    )


def load_submission(path: str | Path) -> dict[str, Any]:
    """``{item_id: entry}`` from a JSON or ``.npz`` submission (validated lazily).

    A JSON entry's prediction fields come as float64 arrays where they convert
    (:func:`_entry_arrays`), each entry's parsed lists freed as it is converted.
    """
    path = Path(path)
    if path.suffix == ".npz":
        return _load_submission_npz(path)
    data = read_bytes(path)
    raw = parse_json_bytes(data, path)
    if not isinstance(raw, dict):
        raise SubmissionError(f"{path}: expected a JSON object {{item_id: prediction}}")
    refuse_repeated_keys(data, raw, path)
    del data
    with gc_paused():
        for key, entry in raw.items():
            raw[key] = _entry_arrays(entry)
    return raw


def _entry_arrays(entry: Any) -> Any:
    """A submission entry with its prediction fields as float64 arrays where they convert,
    anything else as parsed.

    Why: a parsed list holds a Python object per number; arrays let the scoring
    processes share them instead of touching (and so copying) millions of objects.
    The checks stay :func:`validate_prediction`'s, unchanged: :func:`numeric_array`
    makes of such an array what it made of the list (both through
    :func:`as_float64`), and a field that does not convert stays as parsed, for it
    to refuse with the same message.
    """
    if not isinstance(entry, dict):
        return entry
    out = dict(entry)
    for key in PRED_FIELDS.keys() & out.keys():
        # a field that does not convert is kept as parsed, to be refused when scored
        with suppress(Exception):
            out[key] = as_float64(out[key])
    return out


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of a ``.npz``, read once; a truncated or damaged archive (a bad zip, a
    cut-off member, a bad compressed stream) is a :class:`SubmissionError` naming it."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except NPY_ERRORS as exc:
        raise SubmissionError(f"{path}: not a readable .npz ({exc})") from None


def _load_submission_npz(path: Path) -> dict[str, Any]:
    """The entries of a ``.npz`` submission: every array present, one row per id, each
    id once."""
    z = _read_npz(path)
    missing = [k for k in ("id", *PRED_FIELDS) if k not in z]
    if missing:
        raise SubmissionError(f"{path}: missing arrays {missing}")
    ids = [str(i) for i in np.atleast_1d(z["id"])]
    arrays = {k: z[k] for k in PRED_FIELDS}
    refuse_duplicate_ids(ids, path)
    refuse_ragged(arrays, len(ids), path)
    return {i: {k: arrays[k][n] for k in PRED_FIELDS} for n, i in enumerate(ids)}


def save_submission_npz(submission: dict[str, Any], path: str | Path) -> None:
    """Write a submission in the compact ``.npz`` form (all entries validated)."""
    ids = sorted(submission)
    preds = [validate_prediction(submission[i], i) for i in ids]
    sizes = {p.vertices.shape[0] for p in preds}
    if len(sizes) > 1:
        raise SubmissionError(f"N_landmarks_3d sizes differ between entries: {sorted(sizes)}")
    # Any: a ``**`` argument must also fit savez's ``allow_pickle: bool``
    arrays: dict[str, Any] = {
        "id": np.array(ids),
        "68_landmarks_2d": np.stack([p.landmarks_2d for p in preds]).astype(np.float32),
        "N_landmarks_3d": np.stack([p.vertices for p in preds]).astype(np.float32),
        "7_landmarks_3d": np.stack([p.keypoints_7 for p in preds]).astype(np.float32),
        "rotation_matrix": np.stack([p.rotation for p in preds]).astype(np.float32),
    }
    np.savez(path, **arrays)


def _check_gt(g: GroundTruth, where: str) -> GroundTruth:
    """``g`` if its numbers can be scored against, else a :class:`SubmissionError`."""
    for name, arr in (
        ("bbox", g.bbox),
        ("vertices", g.vertices),
        ("model_view_matrix", g.model_view),
        ("projection_matrix", g.projection),
    ):
        check_values(arr, f"{where} {name}")
    if not (g.bbox[2] > 0 and g.bbox[3] > 0):
        raise SubmissionError(
            f"{where} bbox: expected [x, y, w, h] with w, h > 0 (NME divides by sqrt(w h)), "
            f"got {np.asarray(g.bbox).tolist()}"
        )
    if not (np.isfinite(g.image_height) and g.image_height > 0):
        raise SubmissionError(f"{where} image_height: expected > 0, got {g.image_height}")
    return g


def _gt_entry(raw: Any, k: int, path: Path) -> GroundTruth:
    if not isinstance(raw, dict):
        raise SubmissionError(f"{path} [entry {k}]: not an object")
    for key in ("id", "bbox", "vertices", "model_view_matrix", "projection_matrix", "image_height"):
        if key not in raw:
            raise SubmissionError(f"{path} [{raw.get('id', k)}] {key}: missing")
    where = f"{path} [{raw['id']}]"
    try:
        height = float(raw["image_height"])
    except (TypeError, ValueError):
        raise SubmissionError(f"{where} image_height: not a number") from None
    return _check_gt(
        GroundTruth(
            id=str(raw["id"]),
            bbox=numeric_array(raw["bbox"], (4,), f"{where} bbox"),
            vertices=numeric_array(raw["vertices"], (None, 3), f"{where} vertices"),
            model_view=numeric_array(
                raw["model_view_matrix"], (4, 4), f"{where} model_view_matrix"
            ),
            projection=numeric_array(
                raw["projection_matrix"], (4, 4), f"{where} projection_matrix"
            ),
            image_height=height,
            attributes=raw.get("attributes"),
        ),
        where,
    )


def ground_truth_from_entries(
    entries: list[Any], source: str | Path = "ground truth"
) -> list[GroundTruth]:
    """Validated :class:`GroundTruth` from published GT-file entries (each id once)."""
    gt = [_gt_entry(r, k, Path(source)) for k, r in enumerate(entries)]
    refuse_duplicate_ids([g.id for g in gt], Path(source))
    return gt


#: the arrays of a GT ``.npz`` and the shape of one entry's
_GT_NPZ = {
    "id": (),
    "bbox": (4,),
    "vertices": (None, 3),
    "model_view_matrix": (4, 4),
    "projection_matrix": (4, 4),
    "image_height": (),
}


def load_ground_truth(path: str | Path) -> list[GroundTruth]:
    """GT entries from the published JSON or the ``.npz`` form (validated, each id once)."""
    path = Path(path)
    if path.suffix == ".npz":
        return _load_ground_truth_npz(path)
    raw = parse_json_bytes(read_bytes(path), path)
    if not isinstance(raw, list):
        raise SubmissionError(f"{path}: expected a JSON list of GT entries")
    gt = []
    with gc_paused():
        for k, entry in enumerate(raw):
            gt.append(_gt_entry(entry, k, path))
            raw[k] = None  # its parsed lists freed once converted
    refuse_duplicate_ids([g.id for g in gt], path)
    return gt


def _load_ground_truth_npz(path: Path) -> list[GroundTruth]:
    """The entries of a GT ``.npz``: every array present, one row per id of the shape
    :data:`_GT_NPZ` gives, each id once, every entry's numbers checked."""
    a = _read_npz(path)
    missing = [k for k in _GT_NPZ if k not in a]
    if missing:
        raise SubmissionError(f"{path}: missing arrays {missing}")
    ids = [str(i) for i in np.atleast_1d(a["id"])]
    refuse_ragged({k: a[k] for k in _GT_NPZ if k != "id"}, len(ids), path)
    for key, shape in _GT_NPZ.items():
        got = a[key].shape[1:]
        if len(got) != len(shape) or any(
            w is not None and s != w for s, w in zip(got, shape, strict=True)
        ):
            want = "x".join("N" if w is None else str(w) for w in shape) or "a number"
            raise SubmissionError(f"{path}: array {key!r}: expected {want} per entry, got {got}")
    refuse_duplicate_ids(ids, path)
    attrs = json.loads(str(a["attributes_json"])) if "attributes_json" in a else None
    verts = a["vertices"].astype(np.float64)
    return [
        _check_gt(
            GroundTruth(
                id=i,
                bbox=a["bbox"][n].astype(np.float64),
                vertices=verts[n],
                model_view=a["model_view_matrix"][n].astype(np.float64),
                projection=a["projection_matrix"][n].astype(np.float64),
                image_height=float(a["image_height"][n]),
                attributes=None if attrs is None else attrs[n],
            ),
            f"{path} [{i}]",
        )
        for n, i in enumerate(ids)
    ]


def save_ground_truth_npz(gt: list[GroundTruth], path: str | Path) -> None:
    """Write GT entries in the compact ``.npz`` form (:func:`load_ground_truth` reads it)."""
    attrs = [g.attributes for g in gt]
    # Any: a ``**`` argument must also fit savez's ``allow_pickle: bool``
    arrays: dict[str, Any] = {
        "id": np.array([g.id for g in gt]),
        "bbox": np.stack([g.bbox for g in gt]),
        "vertices": np.stack([g.vertices for g in gt]).astype(np.float32),
        "model_view_matrix": np.stack([g.model_view for g in gt]),
        "projection_matrix": np.stack([g.projection for g in gt]),
        "image_height": np.array([g.image_height for g in gt]),
    }
    if any(a is not None for a in attrs):
        arrays["attributes_json"] = np.array(json.dumps(attrs))
    np.savez(path, **arrays)
