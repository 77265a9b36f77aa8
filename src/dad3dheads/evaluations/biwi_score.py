"""``dad3d benchmark pose --dataset biwi``: predicted head rotations against BIWI's.

Per frame (conventions: :mod:`.biwi`):

* **Euler errors**: ``|pitch|``, ``|yaw|``, ``|roll|`` differences in BIWI's
  convention, degrees, wrapped to [-180, 180); MAE is their mean. The
  prediction's angles come from its vision-frame ``R`` through ``M = R F``.
* **Matrix errors** (the DAD-3DHeads paper's): ``||I - R_pred R_gt^T||_F``
  (between 0 and ``2 sqrt 2``) and the angle of ``R_pred R_gt^T`` in degrees,
  with ``R_gt = M_gt F`` (both are the same whether or not ``F`` is applied to
  both rotations).

Protocol ``protocol1`` (the default; the 300W-LP-trained protocol of Hopenet
and FSA-Net) leaves out frames whose ground-truth yaw, pitch or roll exceeds
+-99 degrees (counted and listed); ``raw`` scores every frame. Figures are
means over frames, overall and per sequence.

**Predictions file** (what ``dad3d predict --for biwi`` writes):
``{"predictions": {"<seq>/frame_<n>": {"rotation_matrix": 3x3} , ...}}``, where
an entry may instead give ``"pitch_yaw_roll_deg"`` (BIWI's own angles, for a
method that outputs those) or ``"error"`` (no face found: counted as missing).
npz samples are ``npz/<index>`` (5 digits).

**Frames file** (``frames=``, ``--frames FILE``): the frames to score, for a
published subset such as the 13,219 frames of the 300W-LP-trained papers. One
frame a line, either its id as the report names it (``<seq>/frame_<n>``) or a
path that ends in the frame's sequence folder and one of its files
(``[.../hpdb/]<seq>/frame_<n>_rgb.png``, ``_pose.txt``, ``_depth.bin``; backslash
separators too); sequence and frame numbers compare as numbers (``1/frame_3`` is
``01/frame_00003``). For a pre-cropped ``.npz`` a line is ``npz/<index>`` or the
index. Blank lines and lines starting with ``#`` are skipped. A line that names
no frame of the copy, or one listed twice, is an error naming the file and the
line; the frames are scored in the copy's order.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import read_text
from .biwi import (
    BiwiDataset,
    angles_to_biwi_matrix,
    biwi_matrix_to_angles,
    biwi_matrix_to_rotation,
    rotation_to_biwi_matrix,
)
from .report import EvaluationResult

__all__ = [
    "BIWI_PROTOCOLS",
    "POSE_LIMIT_DEG",
    "read_biwi_frames",
    "read_biwi_predictions",
    "score_biwi",
]

BIWI_PROTOCOLS = ("protocol1", "raw")
POSE_LIMIT_DEG = 99.0
_ANGLES = ("pitch", "yaw", "roll")
#: the paper's figures for its annotations and img2pose on BIWI (its annotation-accuracy table)
PAPER_REFERENCE = (
    "DAD-3DHeads paper, annotation accuracy on BIWI: ||I - R1 R2^T||_F 0.149 and 6.04 deg "
    "for its annotations, 0.228 and 9.34 deg for img2pose"
)


_FRAME_LINE = re.compile(r"(?:^|/)([^/]+)/frame_(\d+)(?:_rgb\.png|_pose\.txt|_depth\.bin)?$")
_NPZ_LINE = re.compile(r"^(?:npz/)?(\d+)$")


def _frame_key(sequence: str, frame: str) -> tuple[str, int]:
    return (str(int(sequence)) if sequence.isdigit() else sequence, int(frame))


def read_biwi_frames(path: str | Path, dataset: BiwiDataset) -> BiwiDataset:
    """``dataset`` restricted to the frames a frames file lists (module docstring)."""
    p = Path(path)
    lines = read_text(p, "the frames file").splitlines()
    index: dict[Any, str]  # an npz index, or (sequence, frame number) -> sample id
    if dataset.kind == "npz":
        index = {s.image: s.id for s in dataset.samples if isinstance(s.image, int)}
    else:
        index = {_frame_key(*s.id.split("/frame_")): s.id for s in dataset.samples}
    chosen: dict[str, int] = {}  # sample id -> the line that listed it
    for n, line in enumerate(lines, 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if dataset.kind == "npz":
            m = _NPZ_LINE.match(text)
            key: Any = int(m.group(1)) if m else None
            want = "'npz/<index>' or an index"
        else:
            m = _FRAME_LINE.search(text.replace("\\", "/"))
            key = _frame_key(m.group(1), m.group(2)) if m else None
            want = "'<seq>/frame_<n>' or a path ending in <seq>/frame_<n>_rgb.png"
        if key is None:
            raise InputError(f"{p}:{n}: expected a BIWI frame, {want}; got {text!r}")
        if key not in index:
            raise InputError(f"{p}:{n}: {text!r} is not a frame of the BIWI copy {dataset.source}")
        sid = index[key]
        if sid in chosen:
            raise InputError(f"{p}:{n}: frame {sid} is listed twice (first on line {chosen[sid]})")
        chosen[sid] = n
    if not chosen:
        raise InputError(f"{p}: lists no frames")
    return replace(dataset, samples=[s for s in dataset.samples if s.id in chosen])


def read_biwi_predictions(path: str | Path) -> dict[str, np.ndarray | str]:
    """Sample id -> the predicted BIWI matrix ``M`` (or the entry's error text)."""
    p = Path(path)
    if p.is_dir():
        p = p / "biwi_predictions.json"
    try:
        data = json.loads(read_text(p, "the predictions"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    preds = data.get("predictions") if isinstance(data, dict) else None
    if not isinstance(preds, dict):
        raise InputError(f"{p}: expected an object with a 'predictions' object (id -> entry)")
    return {str(k): _entry(p, str(k), v) for k, v in preds.items()}


def _entry(path: Path, key: str, value: Any) -> np.ndarray | str:
    if not isinstance(value, dict):
        raise InputError(f"{path}: prediction {key!r} must be an object")
    if "error" in value and "rotation_matrix" not in value:
        return str(value["error"])
    try:
        if "rotation_matrix" in value:
            R = np.asarray(value["rotation_matrix"], np.float64)
            if (
                R.shape != (3, 3)
                or not np.allclose(R @ R.T, np.eye(3), atol=1e-3)
                or np.linalg.det(R) < 0
            ):
                raise ValueError("rotation_matrix is not a 3x3 rotation")
            return rotation_to_biwi_matrix(R)
        a = np.asarray(value["pitch_yaw_roll_deg"], np.float64)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ValueError("pitch_yaw_roll_deg must be 3 finite numbers")
        return angles_to_biwi_matrix(a)
    except (KeyError, TypeError, ValueError) as exc:
        msg = exc.args[0] if isinstance(exc, ValueError) and exc.args else "no rotation_matrix"
        raise InputError(
            f"{path}: prediction {key!r}: {msg} (expected 'rotation_matrix', "
            "'pitch_yaw_roll_deg' or 'error')"
        ) from None


def _wrap(deg: np.ndarray) -> np.ndarray:
    return (deg + 180.0) % 360.0 - 180.0


def _row(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """The errors of one frame from the two BIWI matrices."""
    a_gt, a_pr = biwi_matrix_to_angles(gt), biwi_matrix_to_angles(pred)
    err = np.abs(_wrap(a_pr - a_gt))
    D = biwi_matrix_to_rotation(pred) @ biwi_matrix_to_rotation(gt).T
    frob = float(np.linalg.norm(np.eye(3) - D))
    angle = float(np.degrees(np.arccos(np.clip((np.trace(D) - 1.0) / 2.0, -1.0, 1.0))))
    row = {f"{n}_gt": float(v) for n, v in zip(_ANGLES, a_gt, strict=True)}
    row.update({f"{n}_pred": float(v) for n, v in zip(_ANGLES, a_pr, strict=True)})
    row.update({f"{n}_error": float(v) for n, v in zip(_ANGLES, err, strict=True)})
    row.update(mae=float(err.mean()), frobenius=frob, angle_deg=angle)
    return row


def _means(rows: list[dict[str, Any]]) -> dict[str, Any]:
    keys = ("yaw_error", "pitch_error", "roll_error", "mae", "frobenius", "angle_deg")
    names = ("yaw", "pitch", "roll", "MAE", "frobenius", "angle_deg")
    out: dict[str, Any] = {
        n: (float(np.mean([r[k] for r in rows])) if rows else float("nan"))
        for k, n in zip(keys, names, strict=True)
    }
    out["frames"] = len(rows)
    return out


def score_biwi(
    dataset: BiwiDataset,
    predictions: dict[str, np.ndarray | str],
    protocol: str = "protocol1",
    frames: str | Path | None = None,
) -> EvaluationResult:
    """Score the predicted rotations of a BIWI copy, or of the frames a frames file lists
    (module docstring)."""
    if protocol not in BIWI_PROTOCOLS:
        raise InputError(f"protocol must be one of {BIWI_PROTOCOLS}, got {protocol!r}")
    known = {s.id for s in dataset.samples}
    if frames is not None:
        dataset = read_biwi_frames(frames, dataset)
    rows: list[dict[str, Any]] = []
    missing: list[str] = []
    excluded: list[dict[str, str]] = []
    for s in dataset.samples:
        gt_angles = biwi_matrix_to_angles(s.matrix)
        if protocol == "protocol1" and np.abs(gt_angles).max() > POSE_LIMIT_DEG:
            excluded.append(
                {"id": s.id, "reason": f"ground-truth angle beyond +-{POSE_LIMIT_DEG:g} deg"}
            )
            continue
        pred = predictions.get(s.id)
        if pred is None or isinstance(pred, str):
            missing.append(s.id)
            continue
        rows.append({"id": s.id, "sequence": s.sequence, **_row(s.matrix, pred)})
    unknown = sorted(set(predictions) - known)
    per_seq = {
        seq: _means([r for r in rows if r["sequence"] == seq])
        for seq in sorted({r["sequence"] for r in rows})
    }
    return EvaluationResult(
        benchmark="biwi",
        settings={
            "protocol": protocol,
            "source": str(dataset.source),
            "kind": dataset.kind,
            "frames": "all" if frames is None else f"{frames} ({len(dataset.samples)} frames)",
            "convention": "BIWI (Hopenet / FSA-Net formulas on M), M = R F",
        },
        tables={
            "overall (mean absolute error, degrees; matrix errors)": {"all": _means(rows)},
            "per sequence": per_seq,
        },
        per_sample=rows,
        counts={
            "frames": len(dataset.samples),
            "scored": len(rows),
            "missing": len(missing),
            "left out": len(excluded),
            "unknown ids": len(unknown),
        },
        missing=missing,
        excluded=excluded,
        notes=[PAPER_REFERENCE],
    )
