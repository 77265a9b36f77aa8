"""How much a predicted pose moves when the same face is shown again: mirrored, and with
jittered face boxes (``dad3d benchmark landmarks --stability K``).

For each face found, its image is mirrored and predicted in the mirrored box; the
mirrored result, mirrored back (``M R M`` with ``M = diag(-1, 1, 1)``), is compared with
the face's own pose angle by angle. The face is also predicted from ``K`` face boxes
shifted by up to +-7 % of the box and scaled by up to +-7 %, and the spread (standard
deviation) of each angle over the face's own pose and those ``K`` is taken. The angles
are AFLW2000-3D's (pitch, yaw, roll, degrees; ``docs/conventions.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .predictor import HeadPrediction, Predictor

__all__ = [
    "ANGLES",
    "aflw_euler_deg",
    "jitter_boxes",
    "mirror_rotation",
    "pose_stability",
    "stability_summary",
]

ANGLES = ("yaw", "pitch", "roll")


def aflw_euler_deg(R: np.ndarray) -> dict[str, float]:
    """``{"pitch", "yaw", "roll"}`` in degrees, the AFLW2000-3D convention, of the
    vision-frame rotation ``R`` ``(3, 3)``."""
    import torch

    from ..geometry.euler import matrix_to_euler

    pitch, yaw, roll = (
        math.degrees(float(a)) for a in matrix_to_euler(torch.as_tensor(R), "aflw2000")
    )
    return {"pitch": pitch, "yaw": yaw, "roll": roll}


def mirror_rotation(R: np.ndarray) -> np.ndarray:
    """The rotation of the left/right mirror image of a head rotated by ``R``."""
    M = np.diag([-1.0, 1.0, 1.0])
    return M @ R @ M


def jitter_boxes(
    box: Sequence[float], k: int, rng: np.random.Generator
) -> list[tuple[float, float, float, float]]:
    """``k`` face boxes shifted by up to +-7 % and scaled by up to +-7 % of the box
    ``[x, y, w, h]``."""
    x, y, w, h = box
    out = []
    for _ in range(k):
        dx, dy, ds = rng.uniform(-0.07, 0.07, 3)
        nw, nh = w * (1 + ds), h * (1 + ds)
        cx, cy = x + w / 2 + dx * w, y + h / 2 + dy * h
        out.append((float(cx - nw / 2), float(cy - nh / 2), float(nw), float(nh)))
    return out


def pose_stability(
    predictor: Predictor,
    images: Sequence[np.ndarray],
    heads: Sequence[HeadPrediction | None],
    k: int,
    rng: np.random.Generator,
    rotation_of: Callable[[HeadPrediction], np.ndarray],
) -> list[dict[str, float]]:
    """Per found face (``heads[i]`` of ``images[i]``; ``None``: none found, skipped): the
    pose of its mirror image (mirrored back) against its own (``mirror_<angle>``, degrees)
    and the spread of its pose over itself and ``k`` jittered face boxes
    (``jitter_<angle>_sd``). ``rotation_of``: the rotation a head's pose is read from
    (e.g. ``HeadPrediction.pose_rotation``)."""
    jobs = [(i, h) for i, h in enumerate(heads) if h is not None]
    if not jobs:
        return []
    mirrored, boxes = [], []
    for i, h in jobs:
        W = images[i].shape[1]
        x, y, w, hh = h.bbox
        mirrored.append(np.ascontiguousarray(images[i][:, ::-1]))
        boxes.append([(W - x - w, y, w, hh)])
    mres = predictor.predict_many(mirrored, boxes)
    jres = predictor.predict_many(
        [images[i] for i, _ in jobs], [jitter_boxes(h.bbox, k, rng) for _, h in jobs]
    )
    rows = []
    for (_, h), m, j in zip(jobs, mres, jres, strict=True):
        own = aflw_euler_deg(rotation_of(h))
        back = aflw_euler_deg(mirror_rotation(rotation_of(m.heads[0])))
        row = {f"mirror_{a}": abs(own[a] - back[a]) for a in ANGLES}
        poses = [own] + [aflw_euler_deg(rotation_of(x)) for x in j.heads]
        for a in ANGLES:
            row[f"jitter_{a}_sd"] = float(np.std([p[a] for p in poses]))
        rows.append(row)
    return rows


def stability_summary(rows: Sequence[dict[str, float]], k: int) -> dict[str, float]:
    """The mean of each of :func:`pose_stability`'s rows' values over the faces."""
    out = {"faces": float(len(rows)), "jittered boxes per face": float(k)}
    for key in rows[0]:
        out[f"mean {key}"] = float(np.mean([r[key] for r in rows]))
    return out
