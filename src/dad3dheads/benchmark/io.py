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
silently.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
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


class SubmissionError(ValueError):
    """A malformed file or entry (the message names the file, id and field)."""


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


def _parse_json(path: Path) -> Any:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SubmissionError(f"{path}: cannot read ({exc.strerror})") from exc
    try:
        import orjson

        return orjson.loads(data)
    except ImportError:  # pragma: no cover - orjson is a dependency
        return json.loads(data)
    except ValueError as exc:
        raise SubmissionError(f"{path}: invalid or truncated JSON ({exc})") from exc


def _array(value: Any, shape: tuple[int | None, ...], where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SubmissionError(f"{where}: not a numeric array") from None
    if arr.ndim != len(shape) or any(
        w is not None and s != w for s, w in zip(arr.shape, shape, strict=True)
    ):
        want = "x".join("N" if w is None else str(w) for w in shape)
        raise SubmissionError(f"{where}: expected shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise SubmissionError(f"{where}: contains NaN or inf")
    return arr


def validate_prediction(entry: Any, item_id: str, source: str = "submission") -> Prediction:
    """A :class:`Prediction` from a submission entry, or a :class:`SubmissionError`."""
    if not isinstance(entry, dict):
        raise SubmissionError(f"{source} [{item_id}]: expected an object with {list(PRED_FIELDS)}")
    arrays = {}
    for key, shape in PRED_FIELDS.items():
        if key not in entry:
            raise SubmissionError(f"{source} [{item_id}] {key}: missing")
        arrays[key] = _array(entry[key], shape, f"{source} [{item_id}] {key}")
    R = arrays["rotation_matrix"]
    err = np.abs(R @ R.T - np.eye(3)).max()
    det = np.linalg.det(R)
    if err > 1e-3 or det < 0:
        raise SubmissionError(
            f"{source} [{item_id}] rotation_matrix: not a rotation "
            f"(|R R^T - I| = {err:.2g}, det = {det:.3f})"
        )
    return Prediction(
        arrays["68_landmarks_2d"], arrays["N_landmarks_3d"], arrays["7_landmarks_3d"], R
    )


def load_submission(path: str | Path) -> dict[str, Any]:
    """``{item_id: raw entry}`` from a JSON or ``.npz`` submission (validated lazily)."""
    path = Path(path)
    if path.suffix == ".npz":
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise SubmissionError(f"{path}: not a readable .npz ({exc})") from exc
        with z:
            missing = [k for k in ("id", *PRED_FIELDS) if k not in z.files]
            if missing:
                raise SubmissionError(f"{path}: missing arrays {missing}")
            ids = [str(i) for i in z["id"]]
            arrays = {k: z[k] for k in PRED_FIELDS}
        return {i: {k: arrays[k][n] for k in PRED_FIELDS} for n, i in enumerate(ids)}
    raw = _parse_json(path)
    if not isinstance(raw, dict):
        raise SubmissionError(f"{path}: expected a JSON object {{item_id: prediction}}")
    return raw


def save_submission_npz(submission: dict[str, Any], path: str | Path) -> None:
    """Write a submission in the compact ``.npz`` form (all entries validated)."""
    ids = sorted(submission)
    preds = [validate_prediction(submission[i], i) for i in ids]
    sizes = {p.vertices.shape[0] for p in preds}
    if len(sizes) > 1:
        raise SubmissionError(f"N_landmarks_3d sizes differ between entries: {sorted(sizes)}")
    np.savez(
        path,
        id=np.array(ids),
        **{
            "68_landmarks_2d": np.stack([p.landmarks_2d for p in preds]).astype(np.float32),
            "N_landmarks_3d": np.stack([p.vertices for p in preds]).astype(np.float32),
            "7_landmarks_3d": np.stack([p.keypoints_7 for p in preds]).astype(np.float32),
            "rotation_matrix": np.stack([p.rotation for p in preds]).astype(np.float32),
        },
    )


def _gt_entry(raw: Any, k: int, path: Path) -> GroundTruth:
    if not isinstance(raw, dict):
        raise SubmissionError(f"{path} [entry {k}]: not an object")
    for key in ("id", "bbox", "vertices", "model_view_matrix", "projection_matrix", "image_height"):
        if key not in raw:
            raise SubmissionError(f"{path} [{raw.get('id', k)}] {key}: missing")
    where = f"{path} [{raw['id']}]"
    return GroundTruth(
        id=str(raw["id"]),
        bbox=_array(raw["bbox"], (4,), f"{where} bbox"),
        vertices=_array(raw["vertices"], (None, 3), f"{where} vertices"),
        model_view=_array(raw["model_view_matrix"], (4, 4), f"{where} model_view_matrix"),
        projection=_array(raw["projection_matrix"], (4, 4), f"{where} projection_matrix"),
        image_height=float(raw["image_height"]),
        attributes=raw.get("attributes"),
    )


def ground_truth_from_entries(
    entries: list[Any], source: str | Path = "ground truth"
) -> list[GroundTruth]:
    """Validated :class:`GroundTruth` from published GT-file entries."""
    return [_gt_entry(r, k, Path(source)) for k, r in enumerate(entries)]


def load_ground_truth(path: str | Path) -> list[GroundTruth]:
    """GT entries from the published JSON or the ``.npz`` form."""
    path = Path(path)
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            # each z[key] access reads from the archive again: read every array once
            a = {k: z[k] for k in z.files}
        ids = [str(i) for i in a["id"]]
        attrs = json.loads(str(a["attributes_json"])) if "attributes_json" in a else None
        verts = a["vertices"].astype(np.float64)
        return [
            GroundTruth(
                id=i,
                bbox=a["bbox"][n].astype(np.float64),
                vertices=verts[n],
                model_view=a["model_view_matrix"][n].astype(np.float64),
                projection=a["projection_matrix"][n].astype(np.float64),
                image_height=float(a["image_height"][n]),
                attributes=None if attrs is None else attrs[n],
            )
            for n, i in enumerate(ids)
        ]
    raw = _parse_json(path)
    if not isinstance(raw, list):
        raise SubmissionError(f"{path}: expected a JSON list of GT entries")
    return ground_truth_from_entries(raw, path)


def save_ground_truth_npz(gt: list[GroundTruth], path: str | Path) -> None:
    attrs = [g.attributes for g in gt]
    np.savez(
        path,
        id=np.array([g.id for g in gt]),
        bbox=np.stack([g.bbox for g in gt]),
        vertices=np.stack([g.vertices for g in gt]).astype(np.float32),
        model_view_matrix=np.stack([g.model_view for g in gt]),
        projection_matrix=np.stack([g.projection for g in gt]),
        image_height=np.array([g.image_height for g in gt]),
        **(
            {"attributes_json": np.array(json.dumps(attrs))}
            if any(a is not None for a in attrs)
            else {}
        ),
    )
