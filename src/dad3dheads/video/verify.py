"""Each followed head confirmed on each frame by the face detector, run on its region only.

A tracker that follows a head by its own predictions cannot tell a face from the
wall it drifted onto: the network draws a face in any crop. So every frame, for
every followed head, the detector runs on the square about the head's box
(``region`` times its longer side), brought to ``size`` pixels: a face found
there, overlapping the track, confirms it, with the detector's score and box.

The detector's threshold here is lower than for a whole frame
(``min_score``, default 0.3 against 0.8): the region is known to have held a
face on the previous frame, and RetinaFace's score falls on profiles (0.5 to 0.7
at 85 degrees of yaw on the real-photo turning clip of the tests, 0.999 frontal)
while a region of wall or ceiling scores under 0.1. At 160 pixels a region
costs a fraction of a whole-frame detection.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..data.boxes import box_iou, face_to_head_box
from ..errors import InputError
from .tracking import Box, centre_distance

__all__ = ["RegionVerifier"]


def _resize(image: np.ndarray, width: int, height: int) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.fromarray(image).resize((width, height), Image.Resampling.BILINEAR))


class RegionVerifier:
    """``verifier.for_frame(image)(head_box) -> (head box, score) | None``.

    Args:
        detector: ``image -> list[Detection]``; a
            :class:`~dad3dheads.inference.detector.RetinaFaceDetector` is used through a
            twin with ``min_score`` as its threshold, any other detector as it is.
        region: the side of the square searched, in the head box's longer sides.
        size: the square's side, pixels, when the detector runs on it.
        min_score: the least score that confirms a head.
        min_iou, near: a face confirms the track when its head box overlaps the track's
            by ``min_iou`` or their centres are ``near`` box sizes apart.
    """

    def __init__(
        self,
        detector: Callable[[np.ndarray], Sequence[Any]],
        region: float = 2.0,
        size: int = 160,
        min_score: float = 0.3,
        min_iou: float = 0.3,
        near: float = 0.5,
    ) -> None:
        if not region >= 1.0 or size < 32 or not 0.0 < min_score <= 1.0:
            raise InputError(
                f"region >= 1, size >= 32 and min_score in (0, 1] expected, got {region}, "
                f"{size}, {min_score}"
            )
        from ..inference.detector import RetinaFaceDetector

        if isinstance(detector, RetinaFaceDetector):
            detector = RetinaFaceDetector(
                score_threshold=min_score,
                nms_threshold=detector.nms_threshold,
                min_size=8.0,
                max_pixels=size * size * 4,
            )
        self.detector = detector
        self.region, self.size, self.min_score = float(region), int(size), float(min_score)
        self.min_iou, self.near = min_iou, near

    def for_frame(self, image: np.ndarray) -> Callable[[Box], tuple[Box, float] | None]:
        """The verifier of one frame ``(H, W, 3)`` uint8."""
        return lambda box: self.verify(image, box)

    def verify(self, image: np.ndarray, box: Box) -> tuple[Box, float] | None:
        """The best-scoring face about ``box`` that agrees with it: its head box and score."""
        H, W = image.shape[:2]
        x, y, w, h = box
        side = self.region * max(w, h)
        cx, cy = x + w / 2, y + h / 2
        x0, y0 = int(max(0.0, cx - side / 2)), int(max(0.0, cy - side / 2))
        x1, y1 = int(min(float(W), cx + side / 2)), int(min(float(H), cy + side / 2))
        if x1 - x0 < 8 or y1 - y0 < 8:
            return None
        roi = image[y0:y1, x0:x1]
        k = min(1.0, self.size / max(x1 - x0, y1 - y0))
        if k < 1.0:
            roi = _resize(
                np.ascontiguousarray(roi),
                max(1, round((x1 - x0) * k)),
                max(1, round((y1 - y0) * k)),
            )
        sx, sy = (x1 - x0) / roi.shape[1], (y1 - y0) / roi.shape[0]
        best: tuple[Box, float] | None = None
        for d in self.detector(np.ascontiguousarray(roi)):
            if d.score < self.min_score:
                continue
            bx, by, bw, bh = d.bbox
            head = face_to_head_box((bx * sx + x0, by * sy + y0, bw * sx, bh * sy))
            agrees = box_iou(head, box) >= self.min_iou or centre_distance(head, box) <= self.near
            if agrees and (best is None or d.score > best[1]):
                best = (head, float(d.score))
        return best
