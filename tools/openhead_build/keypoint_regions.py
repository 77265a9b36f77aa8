"""The open head model's analogues of the DAD-3DHeads authors' 191 keypoints.

The authors' keypoints are grouped in named regions (brows, contour, eyes,
forehead, lips, nose); this module builds each region on the template from
the 68 landmarks (:mod:`.landmarks`) and the curves traced
while placing them, snapped to skin vertices, in the authors' region order.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .surface import Point, SurfaceTools, arc_length, sample_polyline

__all__ = ["REGIONS_191", "keypoint_regions_191"]

#: the authors' 191-keypoint regions (file, region, count), in their order
REGIONS_191 = (
    ("brows", "left_brow_bottom", 8),
    ("brows", "left_brow_top", 8),
    ("brows", "right_brow_bottom", 8),
    ("brows", "right_brow_top", 8),
    ("contour", "left_contour", 13),
    ("contour", "right_contour", 13),
    ("eyes", "left_eye_bottom", 11),
    ("eyes", "left_eye_top", 11),
    ("eyes", "right_eye_bottom", 11),
    ("eyes", "right_eye_top", 11),
    ("forehead", "forehead", 7),
    ("lips", "lower_lip_in", 11),
    ("lips", "lower_lip_out", 13),
    ("lips", "upper_lip_in", 11),
    ("lips", "upper_lip_out", 15),
    ("nose", "nose_front_bridge", 8),
    ("nose", "nose_left_bridge", 6),
    ("nose", "nose_left_wing", 5),
    ("nose", "nose_philtrum", 2),
    ("nose", "nose_right_bridge", 6),
    ("nose", "nose_right_wing", 5),
)


def keypoint_regions_191(
    tools: SurfaceTools, lmk: list[Point], info: dict[str, Any], skin: np.ndarray
) -> dict[str, np.ndarray]:
    """Analogues of the authors' 191 keypoints on this mesh ("left" = subject's left, +x).

    Each region is a curve on the template sampled evenly and snapped to the
    nearest skin vertex.
    """
    P = np.stack([tools.position(p) for p in lmk])
    curves = info["curves"]

    def snap(points: np.ndarray) -> np.ndarray:
        return np.array([tools.closest_vertex(p, skin) for p in points], np.int64)

    def along(verts: list[int], n: int) -> np.ndarray:
        pts = np.stack(
            [tools.position(p) for p in sample_polyline(tools, verts, np.linspace(0, 1, n))]
        )
        return snap(pts)

    def front(xy: np.ndarray) -> np.ndarray:
        return snap(np.stack([tools.position(tools.ray_front(x, y)) for x, y in xy]))

    def polyline(points: np.ndarray, n: int) -> np.ndarray:
        s = arc_length(points)
        s = s / s[-1]
        t = np.linspace(0, 1, n)
        return np.stack([np.interp(t, s, points[:, k]) for k in range(3)], axis=1)

    out: dict[str, np.ndarray] = {}
    for side, idx in (("right", list(range(17, 22))), ("left", list(range(22, 27)))):
        brow = P[idx]
        for name, dy in (("bottom", -0.003), ("top", 0.003)):
            pts = polyline(brow, 8)
            out[f"brows/{side}_brow_{name}"] = front(pts[:, :2] + [0.0, dy])
    out["contour/left_contour"] = along(curves["left_contour"], 13)
    out["contour/right_contour"] = along(curves["right_contour"], 13)
    for side in ("left", "right"):
        for part in ("bottom", "top"):
            out[f"eyes/{side}_eye_{part}"] = along(curves[f"{side}_eye_{part}"], 11)
    brow_y = P[17:27, 1].mean()
    xs = np.linspace(-0.045, 0.045, 7)
    out["forehead/forehead"] = front(np.stack([xs, np.full(7, brow_y + 0.03)], 1))
    out["lips/lower_lip_in"] = along(curves["lower_lip_in"], 11)
    out["lips/lower_lip_out"] = snap(polyline(P[[54, 55, 56, 57, 58, 59, 48]], 13))
    out["lips/upper_lip_in"] = along(curves["upper_lip_in"], 11)
    out["lips/upper_lip_out"] = snap(polyline(P[[48, 49, 50, 51, 52, 53, 54]], 15))
    nose = info["nose"]
    ys = np.linspace(nose["y_nasion"], nose["y_tip"], 8)
    out["nose/nose_front_bridge"] = front(np.stack([np.zeros(8), ys], 1))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        ys6 = np.linspace(nose["y_nasion"] - 0.008, nose["y_tip"] + 0.004, 6)
        xs6 = sign * np.linspace(0.006, 0.010, 6)
        out[f"nose/nose_{side}_bridge"] = front(np.stack([xs6, ys6], 1))
        ang = np.linspace(0.2, 1.4, 5)
        cx, cy = sign * nose["alar"] * 0.8, nose["y_sub"] + 0.45 * (nose["y_tip"] - nose["y_sub"])
        r = 0.6 * nose["alar"]
        out[f"nose/nose_{side}_wing"] = front(
            np.stack([cx + sign * r * np.sin(ang), cy + r * np.cos(ang) - 0.3 * r], 1)
        )
    yp = np.linspace(nose["y_sub"], nose["y_upper_lip"], 4)[1:3]
    out["nose/nose_philtrum"] = front(np.stack([np.zeros(2), yp], 1))
    ordered = {f"{f}/{r}": out[f"{f}/{r}"] for f, r, _ in REGIONS_191}
    for (f, r, n), arr in zip(REGIONS_191, ordered.values(), strict=True):
        if len(arr) != n:
            raise RuntimeError(f"region {f}/{r}: {len(arr)} points, expected {n}")
    return ordered
