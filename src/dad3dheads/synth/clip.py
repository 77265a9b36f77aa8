"""A video of a real photo's head turning, with its exact pose on every frame.

A tracker is only tested by a head that turns the way real heads do: to full
profile, up and down, fast, with the face's real texture. Rendered synthetic
heads never break a tracker the way real footage does; a clip made from a real
photo by the profiling renderer (:mod:`dad3dheads.synth.profile`: the photo's
head fitted, textured with its own pixels and re-rendered turned over the
photo's filled background) comes closer, and its labels are exact.

:func:`turning_clip` turns the head through :data:`TURN_AND_NOD` (frontal, to
one full profile, back, to the other, back, down, up, and a fast half turn), with
a slow sway of position and sensor noise on every pixel. The pose of each frame
is the face frame's ``(yaw, pitch, roll)`` (``dad3d`` convention, degrees) of
the rendered head, not the schedule's request.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .profile import Profiler, TexturedHead

__all__ = ["TURN_AND_NOD", "Keyframe", "TurningClip", "turning_clip"]


@dataclass(frozen=True)
class Keyframe:
    """At ``time`` seconds the face looks at ``yaw`` / ``pitch`` degrees (face frame,
    ``dad3d`` convention: + yaw toward image right, + pitch down)."""

    time: float
    yaw: float
    pitch: float


#: frontal -> one profile -> frontal -> the other -> frontal -> down -> up -> frontal ->
#: a fast half turn (70 degrees in 0.3 s, about 4 times a calm turn's speed) and back
TURN_AND_NOD: tuple[Keyframe, ...] = (
    Keyframe(0.0, 0.0, 0.0),
    Keyframe(0.4, 0.0, 0.0),
    Keyframe(1.6, 88.0, 0.0),
    Keyframe(2.0, 88.0, 0.0),
    Keyframe(3.2, 0.0, 0.0),
    Keyframe(4.4, -88.0, 0.0),
    Keyframe(4.8, -88.0, 0.0),
    Keyframe(6.0, 0.0, 0.0),
    Keyframe(6.8, 0.0, 30.0),
    Keyframe(8.0, 0.0, -30.0),
    Keyframe(8.8, 0.0, 0.0),
    Keyframe(9.1, 70.0, 0.0),
    Keyframe(9.4, 0.0, 0.0),
    Keyframe(9.8, 0.0, 0.0),
)


@dataclass
class TurningClip:
    """The frames ``(H, W, 3)`` uint8 at ``fps``, and per frame the exact face-frame pose
    ``(T, 3)`` (yaw, pitch, roll degrees), 68 landmarks ``(T, 68, 2)`` and the head
    model's head box ``(T, 4)`` ``[x, y, w, h]`` (pixels)."""

    frames: list[np.ndarray]
    fps: float
    pose_deg: np.ndarray
    landmarks_68: np.ndarray
    head_boxes: np.ndarray

    @property
    def times(self) -> np.ndarray:
        return np.arange(len(self.frames)) / self.fps


def schedule(keyframes: Sequence[Keyframe], t: float) -> tuple[float, float]:
    """The requested ``(yaw, pitch)`` at ``t`` seconds: eased (cosine) between keyframes,
    held before the first and after the last."""
    ks = list(keyframes)
    if t <= ks[0].time:
        return ks[0].yaw, ks[0].pitch
    for a, b in itertools.pairwise(ks):
        if t <= b.time:
            u = (t - a.time) / (b.time - a.time) if b.time > a.time else 1.0
            w = 0.5 - 0.5 * math.cos(math.pi * u)
            return a.yaw + w * (b.yaw - a.yaw), a.pitch + w * (b.pitch - a.pitch)
    return ks[-1].yaw, ks[-1].pitch


def turning_clip(
    image: np.ndarray,
    landmarks: np.ndarray,
    keyframes: Sequence[Keyframe] = TURN_AND_NOD,
    fps: float = 15.0,
    sway_px: float = 0.03,
    noise: float = 2.0,
    seed: int = 0,
    profiler: Profiler | None = None,
    visible: np.ndarray | None = None,
) -> TurningClip:
    """The photo's head turned through ``keyframes`` at ``fps`` (module docstring).

    Args:
        image: the photo ``(H, W, 3)`` uint8 RGB.
        landmarks: its face's 68 landmarks ``(68, 2)`` (``visible`` ``(68,)`` marks
            the usable ones of a partial set).
        keyframes: the turn (:data:`TURN_AND_NOD`); times increasing, from 0.
        fps: frames per second.
        sway_px: the head's slow sway (a figure-of-eight), as a fraction of the photo's
            shorter side.
        noise: sensor noise, grey levels (standard deviation), fresh on every frame.
        seed: the noise's seed.
        profiler: the renderer (a new one on the open head model by default).
    """
    ks = list(keyframes)
    if not ks or any(b.time < a.time for a, b in itertools.pairwise(ks)):
        raise InputError("keyframes must be a non-empty list in time order")
    if not fps > 0:
        raise InputError(f"fps must be positive, got {fps}")
    profiler = profiler or Profiler()
    head: TexturedHead = profiler.prepare(image, landmarks, visible)
    yaw0, pitch0, _ = profiler.face_pose_deg(head.fit.rotation)
    rng = np.random.default_rng(seed)
    H, W = image.shape[:2]
    amp = sway_px * min(H, W)
    n = math.floor(ks[-1].time * fps) + 1
    frames, poses, lms, boxes = [], [], [], []
    for i in range(n):
        t = i / fps
        yaw, pitch = schedule(ks, t)
        shift = (amp * math.sin(2 * math.pi * t / 5.0), 0.5 * amp * math.sin(4 * math.pi * t / 5.0))
        view = profiler.turned(head, yaw - yaw0, pitch - pitch0, shift)
        img = view.image.astype(np.float64) + rng.normal(0.0, noise, view.image.shape)
        frames.append(np.clip(np.round(img), 0, 255).astype(np.uint8))
        poses.append(view.pose_deg)
        lms.append(view.landmarks_68)
        lo, hi = view.head_points.min(0), view.head_points.max(0)
        boxes.append([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]])
    return TurningClip(frames, float(fps), np.asarray(poses), np.asarray(lms), np.asarray(boxes))
