"""AFLW's 21-point annotations with a yaw label, as partial 68-point samples.

The layout read (``--protocol aflw21``) is a JSON Lines file, one face per line::

    {"image": "images/NAME.jpg", "split": "train"|"val",
     "points_21": [[x, y] or null, ... 21], "yaw_deg": float, "yaw_over_90": bool}

Points are corner-origin pixels of the image (docs/conventions.md §5); ``null`` is
a point that is not visible or not labelled. ``yaw_deg`` has the sign of
AFLW2000-3D's ``Pose_Para`` yaw (the ``aflw2000`` Euler convention), and
``yaw_over_90`` marks full profiles whose label is past 90 degrees (treated as
"at least 90", not as a precise angle).

Only the AFLW points with a close iBUG-68 counterpart are used as 68-point
targets (:data:`AFLW21_TO_IBUG68`): the brow ends and centres, the eye
corners, the nose tip, the mouth corners and the chin. The pupils, the ear
lobes, the alar wings and the mouth centre have no iBUG point at the same
place and are left out; every other 68 point is marked not visible, so the
losses and the NME see only the mapped ones.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..defaults import LANDMARK_SPLITS
from ..errors import InputError
from .landmarks2d import LandmarkDataError, LandmarkSample

__all__ = ["AFLW21_TO_IBUG68", "SPLITS", "read_aflw21"]

#: AFLW ``points_21`` index -> 0-based iBUG-68 index, for the points at the same
#: anatomical place: brows (outer end, centre, inner end of each), eye corners,
#: nose tip (30: on profiles the most protruding point), mouth corners, chin.
AFLW21_TO_IBUG68: dict[int, int] = {
    0: 17,
    1: 19,
    2: 21,
    3: 22,
    4: 24,
    5: 26,
    6: 36,
    8: 39,
    9: 42,
    11: 45,
    14: 30,
    17: 48,
    19: 54,
    20: 8,
}

SPLITS = LANDMARK_SPLITS


def _record(line: str, where: str) -> dict[str, Any]:
    try:
        rec = json.loads(line)
    except json.JSONDecodeError as exc:
        raise LandmarkDataError(f"{where}: not a JSON record ({exc.msg})") from None
    if not isinstance(rec, dict) or not isinstance(rec.get("image"), str):
        raise LandmarkDataError(f"{where}: each record needs an 'image' path")
    pts = rec.get("points_21")
    if not isinstance(pts, list) or len(pts) != 21:
        raise LandmarkDataError(f"{where}: 'points_21' must be 21 [x, y] or null entries")
    yaw = rec.get("yaw_deg")
    if not isinstance(yaw, int | float) or isinstance(yaw, bool) or not math.isfinite(yaw):
        raise LandmarkDataError(f"{where}: 'yaw_deg' must be a finite number")
    return rec


def _points68(pts: list[Any], where: str) -> tuple[np.ndarray, np.ndarray]:
    """The mapped points as ``(68, 2)`` (zeros where absent) and their ``(68,)`` mask."""
    out = np.zeros((68, 2))
    visible = np.zeros(68, dtype=bool)
    for k, j in AFLW21_TO_IBUG68.items():
        p = pts[k]
        if p is None:
            continue
        try:
            xy = np.asarray(p, dtype=np.float64)
        except (TypeError, ValueError):
            xy = np.empty(0)
        if xy.shape != (2,) or not np.isfinite(xy).all():
            raise LandmarkDataError(f"{where}: point {k} must be [x, y] numbers or null")
        out[j], visible[j] = xy, True
    return out, visible


def read_aflw21(
    path: str | Path, split: str = "all", images: str | Path | None = None
) -> list[LandmarkSample]:
    """The faces of ``split`` (``train``, ``val`` or ``all``) of an AFLW-21 JSON Lines
    file, as :class:`LandmarkSample` with ``visible`` (the mapped points present),
    ``yaw_deg`` (``aflw2000`` convention) and ``yaw_beyond_90``.

    Images are relative to ``images`` (default: the file's folder). A face with
    fewer than 2 mapped points, which no loss or NME can use, is an error naming
    its line, not skipped."""
    path = Path(path)
    if split not in SPLITS:
        raise InputError(f"split must be one of {SPLITS}, got {split!r}")
    base = Path(images) if images else path.parent
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise LandmarkDataError(f"{path}: cannot read as AFLW-21 JSON Lines ({exc})") from None
    out, seen = [], set()
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        where = f"{path}:{n}"
        rec = _record(line, where)
        if split != "all" and rec.get("split") != split:
            continue
        item_id = rec["image"]
        if item_id in seen:
            raise LandmarkDataError(f"{where}: duplicate image {item_id!r}")
        seen.add(item_id)
        image = (base / item_id).resolve()
        if not image.is_relative_to(base.resolve()):
            raise LandmarkDataError(f"{where}: image {item_id!r} lies outside {base}")
        pts, visible = _points68(rec["points_21"], where)
        if visible.sum() < 2:
            raise LandmarkDataError(
                f"{where}: {int(visible.sum())} of the points that map to iBUG-68 are present "
                "(at least 2 are needed)"
            )
        out.append(
            LandmarkSample(
                item_id,
                image,
                pts,
                visible=visible,
                subset=f"aflw21/{rec.get('split', '')}",
                yaw_deg=float(rec["yaw_deg"]),
                yaw_beyond_90=bool(rec.get("yaw_over_90", False)),
            )
        )
    if not out:
        raise LandmarkDataError(f"{path}: no faces in split {split!r}")
    return out
