"""The real-photo landmark and head-pose benchmark (``dad3d benchmark landmarks``).

Per face (``docs/conventions.md`` §9 for the definitions):

* **NME** of all 68 points and of the 51 inner points (brows, nose, eyes,
  mouth: iBUG 17-67), the mean point-to-point error divided by the ground
  truth's 68-point box size ``sqrt(w h)``; beside it the same errors divided
  by the inter-ocular distance (outer eye corners, points 36 and 45). Only
  points the ground truth marks visible are scored when it has a mask, and
  the box is then that of the visible points (AFLW's 21-point protocol). A
  face without both outer eye corners (a profile of AFLW's protocol) has no
  inter-ocular NME: it is left out of those two means, not divided by a
  distance the ground truth does not give.
* **Pose MAE**: absolute yaw, pitch and roll differences in the AFLW2000-3D
  convention (``geometry.euler`` ``"aflw2000"``), wrapped to [-180, 180);
  faces whose reference has an angle beyond +-99 degrees are left out of the
  pose figures (the usual AFLW2000-3D protocol; they are still counted and
  listed). The reference is the dataset's pose where it has one, else the
  pose of the head model fitted to the ground-truth landmarks (the result
  says which).
* **Yaw bands** 0-30, 30-60 and 60-90 degrees of the reference |yaw| (a face
  beyond 90 counts in the last band). A set with a yaw label alone (AFLW,
  ``--protocol aflw21``) is banded by it and scored on yaw only.
* A face the detector misses is counted (``missed``) and listed, never
  scored as if it had been found.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..data.landmarks2d import LandmarkSample
from ..errors import InputError
from ..io import atomic_write_bytes, atomic_write_json

__all__ = [
    "INTEROCULAR",
    "POSE_LIMIT_DEG",
    "YAW_BANDS",
    "LandmarkBenchmarkResult",
    "LandmarkPrediction",
    "angle_difference_deg",
    "landmark_nme",
    "score_landmarks",
    "write_landmark_report",
]

INTEROCULAR = (36, 45)  # outer eye corners, iBUG order
POSE_LIMIT_DEG = 99.0
YAW_BANDS = ((0.0, 30.0), (30.0, 60.0), (60.0, 90.0))
_ANGLES = ("yaw", "pitch", "roll")
_NMES = ("nme68", "nme51", "nme68_io", "nme51_io", "nme68_3d")


@dataclass
class LandmarkPrediction:
    """What is scored of one predicted face.

    Attributes:
        landmarks: ``(68, 2)`` image pixels (corner origin).
        pose_deg: ``{"pitch", "yaw", "roll"}`` in the AFLW2000-3D convention, or ``None``.
        landmarks_3d: ``(68, 2)`` the same face with the other jaw line (the head
            model's fixed, 3D-consistent points where ``landmarks`` has the visible
            contour), scored as ``nme68_3d``; ``None``: not reported.
    """

    landmarks: np.ndarray
    pose_deg: dict[str, float] | None = None
    landmarks_3d: np.ndarray | None = None


def angle_difference_deg(a: float, b: float) -> float:
    """``a - b`` wrapped to [-180, 180) degrees."""
    return (a - b + 180.0) % 360.0 - 180.0


def landmark_nme(
    pred: np.ndarray, gt: np.ndarray, visible: np.ndarray | None = None
) -> dict[str, float]:
    """The four NMEs of one face, in percent (module docstring)."""
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    if pred.shape != (68, 2) or gt.shape != (68, 2):
        raise InputError(f"expected (68, 2) points, got {pred.shape} and {gt.shape}")
    vis = np.ones(68, bool) if visible is None else np.asarray(visible, bool)
    shown = gt[vis] if vis.any() else gt  # the box of the points the face has
    lo, hi = shown.min(0), shown.max(0)
    box = math.sqrt(max(float(np.prod(hi - lo)), 1e-12))
    io_dist = float(np.linalg.norm(gt[INTEROCULAR[0]] - gt[INTEROCULAR[1]]))
    if not vis[list(INTEROCULAR)].all() or io_dist <= 1e-9:
        io_dist = math.nan  # no inter-ocular distance: the two io NMEs are NaN (left out)
    err = np.linalg.norm(pred - gt, axis=1)
    inner = vis.copy()
    inner[:17] = False
    e68 = float(err[vis].mean()) if vis.any() else math.nan
    e51 = float(err[inner].mean()) if inner.any() else math.nan
    return {
        "nme68": 100 * e68 / box,
        "nme51": 100 * e51 / box,
        "nme68_io": 100 * e68 / io_dist,
        "nme51_io": 100 * e51 / io_dist,
    }


def _band(yaw: float | None) -> str:
    if yaw is None:
        return ""
    a = abs(yaw)
    for lo, hi in YAW_BANDS:
        if lo <= a < hi:
            return f"{lo:g}-{hi:g}"
    return f"{YAW_BANDS[-1][0]:g}-{YAW_BANDS[-1][1]:g}"


@dataclass
class LandmarkBenchmarkResult:
    overall: dict[str, float | None]
    bands: dict[str, dict[str, float | None]]
    counts: dict[str, int]
    per_sample: list[dict[str, Any]]
    settings: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "settings": self.settings,
            "counts": self.counts,
            "overall": self.overall,
            "yaw_bands": self.bands,
            **self.extra,
        }


def _summarise(rows: list[dict[str, Any]]) -> dict[str, float | None]:
    out: dict[str, float | None] = {"samples": float(len(rows))}
    found = [r for r in rows if r["detected"]]
    out["detected"] = float(len(found))
    for k in _NMES:
        vals = [r[k] for r in found if r[k] is not None and not math.isnan(r[k])]
        out[k] = float(np.mean(vals)) if vals else None
    posed = [r for r in found if r["pose_scored"]]
    out["pose_samples"] = float(len(posed))
    for a in _ANGLES:  # an angle alone (a yaw label) is scored where it is known
        errs = [abs(r[f"{a}_error"]) for r in found if r[f"{a}_error"] is not None]
        out[f"{a}_mae"] = float(np.mean(errs)) if errs else None
    maes = [out[f"{a}_mae"] for a in _ANGLES]
    out["pose_mae"] = float(np.mean(maes)) if posed else None  # type: ignore[arg-type]
    return out


def score_landmarks(
    samples: Sequence[LandmarkSample],
    predictions: Sequence[LandmarkPrediction | None],
    reference_pose: Sequence[dict[str, float] | None] | None = None,
    *,
    reference_source: str = "dataset",
    settings: dict[str, Any] | None = None,
) -> LandmarkBenchmarkResult:
    """Score one prediction (or ``None``: missed) per sample (module docstring).

    ``reference_pose`` (one per sample, AFLW2000-3D degrees, or ``None``)
    defaults to the samples' own ``pose_deg``; ``reference_source`` says where
    it came from (``dataset``, or ``fit`` for the fitted head model). A sample
    without a reference pose but with a yaw label alone (``yaw_deg``, AFLW) is
    put in its yaw band and scored on yaw only (``yaw_mae``; not in ``pose_mae``,
    which needs all three angles), except past 90 degrees, where the label is
    only a lower bound.
    """
    if len(predictions) != len(samples):
        raise InputError(f"{len(samples)} samples but {len(predictions)} predictions")
    refs = [s.pose_deg for s in samples] if reference_pose is None else list(reference_pose)
    if len(refs) != len(samples):
        raise InputError(f"{len(samples)} samples but {len(refs)} reference poses")
    rows = []
    for s, p, ref in zip(samples, predictions, refs, strict=True):
        row: dict[str, Any] = {"id": s.item_id, "subset": s.subset, "detected": p is not None}
        row.update(dict.fromkeys(_NMES))
        for a in _ANGLES:
            row[f"ref_{a}"] = None if ref is None else float(ref[a])
            row[f"pred_{a}"] = row[f"{a}_error"] = None
        yaw_only = ref is None and s.yaw_deg is not None  # a yaw label alone (AFLW)
        if yaw_only:
            row["ref_yaw"] = float(s.yaw_deg)  # type: ignore[arg-type]
        row["band"] = _band(row["ref_yaw"])
        row["pose_scored"] = False
        if p is not None:
            nmes = landmark_nme(p.landmarks, s.landmarks, s.visible)
            if p.landmarks_3d is not None:
                nmes["nme68_3d"] = landmark_nme(p.landmarks_3d, s.landmarks, s.visible)["nme68"]
            row.update({k: None if math.isnan(v) else v for k, v in nmes.items()})
            if p.pose_deg is not None:
                for a in _ANGLES:
                    row[f"pred_{a}"] = float(p.pose_deg[a])
            if yaw_only and p.pose_deg is not None and not s.yaw_beyond_90:
                row["yaw_error"] = angle_difference_deg(float(p.pose_deg["yaw"]), row["ref_yaw"])
            if (
                ref is not None
                and p.pose_deg is not None
                and all(abs(float(ref[a])) <= POSE_LIMIT_DEG for a in _ANGLES)
            ):
                row["pose_scored"] = True
                for a in _ANGLES:
                    row[f"{a}_error"] = angle_difference_deg(float(p.pose_deg[a]), float(ref[a]))
        rows.append(row)
    bands = {}
    for lo, hi in YAW_BANDS:
        name = f"{lo:g}-{hi:g}"
        bands[name] = _summarise([r for r in rows if r["band"] == name])
    counts = {
        "samples": len(rows),
        "detected": sum(r["detected"] for r in rows),
        "missed": sum(not r["detected"] for r in rows),
        "with_reference_pose": sum(r["ref_pitch"] is not None for r in rows),
        "with_yaw_label_alone": sum(
            r["ref_pitch"] is None and r["ref_yaw"] is not None for r in rows
        ),
        "pose_scored": sum(r["pose_scored"] for r in rows),
        "pose_beyond_limit": sum(
            r["ref_pitch"] is not None and any(abs(r[f"ref_{a}"]) > POSE_LIMIT_DEG for a in _ANGLES)
            for r in rows
        ),
    }
    st = dict(settings or {})
    st.setdefault("reference_pose", reference_source)
    st.setdefault("pose_limit_deg", POSE_LIMIT_DEG)
    st.setdefault("euler_convention", "aflw2000")
    return LandmarkBenchmarkResult(_summarise(rows), bands, counts, rows, st)


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.{digits}f}"


def markdown(res: LandmarkBenchmarkResult) -> str:
    c, s = res.counts, res.settings
    lines = [
        "# Landmark and head-pose benchmark",
        "",
        f"{c['samples']} faces, {c['detected']} detected, {c['missed']} missed; pose scored on "
        f"{c['pose_scored']} (reference: {s.get('reference_pose')}; {c['pose_beyond_limit']} "
        f"beyond +-{s.get('pose_limit_deg'):g} deg left out). NME in % of the ground truth's "
        "68-point box sqrt(w h) (io: of the outer-eye-corner distance); angles in degrees, "
        "AFLW2000-3D convention. NME 68 (3D jaw): the jaw line on the head model's fixed "
        "points instead of the visible contour.",
        "",
        "| | faces | NME 68 | NME inner 51 | NME 68 (io) | NME 51 (io) | NME 68 (3D jaw) | yaw "
        "| pitch | roll | pose MAE |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, row in [("all", res.overall)] + [(f"yaw {k}", v) for k, v in res.bands.items()]:
        lines.append(
            f"| {name} | {int(row['samples'] or 0)} | "
            + " | ".join(_fmt(row[k]) for k in _NMES)
            + " | "
            + " | ".join(_fmt(row[f"{a}_mae"]) for a in _ANGLES)
            + f" | {_fmt(row['pose_mae'])} |"
        )
    for title, block in res.extra.items():
        lines += ["", f"## {title}", ""]
        if isinstance(block, dict):
            lines += ["| measure | value |", "|---|---|"]
            lines += [
                f"| {k} | {_fmt(v, 3) if isinstance(v, float) else v} |" for k, v in block.items()
            ]
    missed = [r["id"] for r in res.per_sample if not r["detected"]]
    if missed:
        lines += ["", "## Missed faces", "", *[f"* {m}" for m in missed]]
    return "\n".join(lines) + "\n"


def _csv(rows: list[dict[str, Any]]) -> bytes:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue().encode()


def _plots(res: LandmarkBenchmarkResult, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    fig, ax = plt.subplots(figsize=(5, 4))
    n = max(res.counts["samples"], 1)
    for key, label in (("nme51", "inner 51"), ("nme68", "all 68")):
        vals = np.sort([r[key] for r in res.per_sample if r["detected"] and r[key] is not None])
        if len(vals):
            ax.plot(vals, np.arange(1, len(vals) + 1) / n, label=label)  # misses never reach 1
    ax.set_xlim(0, 15)
    ax.set_ylim(0, 1)
    ax.set_xlabel("NME (% of sqrt(w h))")
    ax.set_ylabel("share of faces")
    ax.set_title("Cumulative error distribution")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    p = out / "ced.png"
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110)
    plt.close(fig)
    atomic_write_bytes(p, buf.getvalue())
    written.append(p)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    names = list(res.bands)
    x = np.arange(len(names))
    for i, (key, label) in enumerate((("nme51", "NME inner 51"), ("pose_mae", "pose MAE (deg)"))):
        heights = [res.bands[k][key] or 0.0 for k in names]
        ax.bar(x + (i - 0.5) * 0.38, heights, 0.38, label=label)
    ax.set_xticks(x, [f"|yaw| {k}\n({int(res.bands[k]['samples'] or 0)})" for k in names])
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    p = out / "yaw_bands.png"
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110)
    plt.close(fig)
    atomic_write_bytes(p, buf.getvalue())
    written.append(p)
    return written


def write_landmark_report(res: LandmarkBenchmarkResult, out: str | Path) -> list[Path]:
    """``results.json``, ``per_sample.csv``, ``tables.md``, ``ced.png``, ``yaw_bands.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "results.json", out / "per_sample.csv", out / "tables.md"]
    atomic_write_json(paths[0], res.to_json())
    atomic_write_bytes(paths[1], _csv(res.per_sample))
    atomic_write_bytes(paths[2], markdown(res).encode())
    return paths + _plots(res, out)
