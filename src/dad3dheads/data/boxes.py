"""Box rules between a face detector's box, a 68-landmark box and the dataset's head box.

DAD-3DNet is trained on the dataset's HEAD boxes (the whole head, hair and
ears included), cropped with a 10 % margin per side. A face detector gives a
tighter FACE box, and real-photo landmark datasets give 68 points, so:

* :func:`face_to_head_box` maps a face box to a head box: the same centre
  shifted by ``HEAD_BOX_SHIFT`` (fractions of the face box's width / height),
  sides ``HEAD_BOX_SCALE`` times the face box's. Measured by
  ``tools/calibrate_head_box.py`` (the detector on synthetic images with
  ground-truth head boxes; medians, quoted in ``docs/inference.md``).
* :func:`landmarks_to_face_box` maps the box of 68 landmarks to the box the
  detector draws around that face, by the same kind of rule with
  ``LANDMARK_FACE_SCALE`` / ``LANDMARK_FACE_SHIFT`` (fractions of the landmark
  box), measured by ``tools/calibrate_landmark_box.py`` on the detected faces
  of a real-photo landmark set (medians, quoted in ``docs/inference.md``). It
  stands in for the detector where a face's box must come from its landmarks
  (``dad3d benchmark landmarks --gt-box``, training faces the detector misses).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "HEAD_BOX_SCALE",
    "HEAD_BOX_SHIFT",
    "LANDMARK_FACE_SCALE",
    "LANDMARK_FACE_SHIFT",
    "box_iou",
    "face_to_head_box",
    "landmark_box",
    "landmarks_to_face_box",
    "scale_box",
]

Box = tuple[float, float, float, float]

# medians measured by tools/calibrate_head_box.py on 400 detected faces of a
# synthetic test split (docs/inference.md); x shift set to 0 by symmetry (measured 0.02)
HEAD_BOX_SCALE = (1.30, 1.19)
HEAD_BOX_SHIFT = (0.0, -0.073)
# medians measured by tools/calibrate_landmark_box.py on the detected faces of the
# real photos' training split, 2,012 faces (docs/results.md, docs/conventions.md §10);
# x shift set to 0 by symmetry (measured -0.009)
LANDMARK_FACE_SCALE = (0.96, 1.33)
LANDMARK_FACE_SHIFT = (0.0, -0.185)


def scale_box(box: Box, scale: tuple[float, float], shift: tuple[float, float]) -> Box:
    """``[x, y, w, h]`` scaled about its centre shifted by ``shift`` (fractions of w / h)."""
    x, y, w, h = (float(v) for v in box)
    cx = x + w / 2 + shift[0] * w
    cy = y + h / 2 + shift[1] * h
    hw, hh = w * scale[0], h * scale[1]
    return (cx - hw / 2, cy - hh / 2, hw, hh)


def face_to_head_box(
    face_xywh: Box,
    scale: tuple[float, float] = HEAD_BOX_SCALE,
    shift: tuple[float, float] = HEAD_BOX_SHIFT,
) -> Box:
    """The dataset-style head box of a detector's face box (see the module docstring)."""
    return scale_box(face_xywh, scale, shift)


def landmark_box(points: np.ndarray) -> Box:
    """``[x, y, w, h]`` of ``(N, 2)`` points."""
    pts = np.asarray(points, np.float64)
    lo, hi = pts.min(0), pts.max(0)
    return (float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1]))


def landmarks_to_face_box(
    points: np.ndarray,
    scale: tuple[float, float] = LANDMARK_FACE_SCALE,
    shift: tuple[float, float] = LANDMARK_FACE_SHIFT,
) -> Box:
    """The detector-style face box of a face's 68 landmarks ``(68, 2)`` (module docstring)."""
    return scale_box(landmark_box(points), scale, shift)


def box_iou(a: Box, b: Box) -> float:
    """Intersection over union of two ``[x, y, w, h]`` boxes."""
    ax0, ay0, aw, ah = a
    bx0, by0, bw, bh = b
    iw = max(0.0, min(ax0 + aw, bx0 + bw) - max(ax0, bx0))
    ih = max(0.0, min(ay0 + ah, by0 + bh) - max(ay0, by0))
    inter = iw * ih
    union = aw * ah + bw * bh - inter
    return inter / union if union > 0 else 0.0
