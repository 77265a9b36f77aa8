"""Heads followed from frame to frame, each with an id that stays while the head is seen.

Running the face detector on the whole of every frame costs as much as the
network on a small machine, so a head, once found, is followed: the next
frame's crop is made from the head box of the previous frame's predicted mesh
(the extent of the head model's head vertices, the box the network was trained
on; it holds at every yaw, where the 68 landmarks' box of a profile does not).
A followed head is **verified on every frame**: the detector runs on a small
region about its box (:mod:`dad3dheads.video.verify`, a few milliseconds) and a
face there, overlapping the track, confirms it (the box is moved to that face's
when the two disagree). A frame that confirms it neither by that nor by a
whole-frame detection is a *missed* frame; after ``max_missed`` missed frames
in a row the track ends, and its id is never used again; an unconfirmed track
whose box moves further than ``max_drift`` box sizes from where it was last
confirmed is lost at once (not reported, and taken back by a detection of its
head near where it was last confirmed). So a track that drifts off its face (onto a wall, a
ceiling) ends instead of living on, while a profile the detector cannot find,
which stays where it was, is followed.

The detector runs on the whole frame every ``detect_every`` frames, and on
every frame while a track is missed, lost, or none is followed. A whole-frame
detection is matched to the tracks one to one (the Hungarian method) at the
cost ``(1 - IoU) + d + c`` of the detection's head box
(:func:`~dad3dheads.data.boxes.face_to_head_box`) and the track's: ``d`` the
mean distance of the detector's five keypoints to the track's landmarks' and
``c`` the distance of the boxes' centres, both in box sizes (at most 1 each). A
pair matches when the boxes overlap by ``min_iou`` or their centres are less
than ``near`` box sizes apart. Then:

* a matched track keeps its box unless that overlaps the detection's by less
  than ``reanchor_iou``: then the detection's is used;
* a detection that matched nothing is **never a second head on a followed
  one**: one overlapping a track at all (IoU above 0, or its centre inside the
  track's box) is dropped;
* else, if a missed or lost track was last confirmed near it (centres within
  ``near`` box sizes, growing by that much per missed frame), that track takes
  it, keeping its id: it is the same head, found again after drifting or
  leaving the picture for a moment;
* else it starts a new track with the next id.

A track whose box leaves the picture (less than ``min_visible`` of it inside)
is lost: not predicted, not reported, kept for a detection to take it back.
Two tracks that come to follow one head (their boxes overlap by
``duplicate_iou`` or their centres are within ``near`` / 2 box sizes) become
one: the older keeps its id.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..data.boxes import (
    HEAD_BOX_SCALE,
    HEAD_BOX_SHIFT,
    box_iou,
    face_to_head_box,
    landmarks_to_face_box,
)
from ..errors import InputError

__all__ = [
    "Job",
    "Track",
    "Tracker",
    "TrackerParams",
    "Verifier",
    "centre_distance",
    "face_box_of_head_box",
    "keypoints_of_landmarks",
    "visible_fraction",
]

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class TrackerParams:
    """The tracker's settings (module docstring).

    Attributes:
        detect_every: the detector runs on the whole of every ``detect_every``-th frame
            (1: every frame), and whenever no head is followed or a track is missed or
            lost.
        max_missed: a track ends after this many frames in a row on which nothing
            confirmed it (neither its region's detection nor a whole-frame one): a
            profile the detector no longer finds is followed that long.
        max_drift: a track whose region holds no face and whose box moved further than
            this from its last confirmed box (centres, in box sizes) is lost at once (not
            reported; a detection near its last confirmed box takes it back): a head in
            profile stays where it was confirmed, a track sliding off its face does not.
        min_iou: head-box overlap at which a detection matches a track.
        near: centre distance, in box sizes, at which a detection matches a track
            (and, per missed frame, at which a missed track takes a detection back).
        reanchor_iou: a track whose box overlaps its confirming detection's by less
            takes the detection's box.
        duplicate_iou: two tracks whose boxes overlap by this much are one head.
        min_visible: a box with less of its area inside the picture is lost.
        min_size: a box with a shorter side (pixels) is lost.
        verify: confirm each followed head on each frame by a detection on its region
            (off: only whole-frame detections confirm, every ``detect_every`` frames).
    """

    detect_every: int = 5
    max_missed: int = 30
    max_drift: float = 1.0
    min_iou: float = 0.3
    near: float = 0.5
    reanchor_iou: float = 0.5
    duplicate_iou: float = 0.5
    min_visible: float = 0.5
    min_size: float = 8.0
    verify: bool = True

    def __post_init__(self) -> None:
        if self.detect_every < 1:
            raise InputError(f"detect_every must be at least 1, got {self.detect_every}")
        if self.max_missed < 0:
            raise InputError(f"max_missed must be at least 0, got {self.max_missed}")
        if not self.max_drift > 0:
            raise InputError(f"max_drift must be positive, got {self.max_drift}")
        for name in ("min_iou", "near", "reanchor_iou", "duplicate_iou", "min_visible"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise InputError(f"{name} must lie in (0, 1], got {value}")


@dataclass
class Track:
    """One head over time.

    Attributes:
        id: its number, from 1, never reused within a video.
        box: the head box ``[x, y, w, h]`` its next crop is made from.
        landmarks: the last frame's raw 68 landmarks ``(68, 2)`` (``None`` before its
            first prediction).
        score: the detector's confidence when it last confirmed the head (1.0 for a
            given box).
        missed: frames in a row on which nothing confirmed it (0: confirmed).
        lost: its box left the picture; it is not predicted until a detection takes
            it back.
        confirmed_box: its box on the last frame that confirmed it.
        first_frame, last_frame: the frames it was first and last reported on.
        frames: how many frames it was reported on.
    """

    id: int
    box: Box
    landmarks: np.ndarray | None = None
    score: float = 1.0
    missed: int = 0
    lost: bool = False
    confirmed_box: Box | None = None
    first_frame: int = -1
    last_frame: int = -1
    frames: int = 0

    def summary(self) -> dict[str, int]:
        """``{"track_id", "first_frame", "last_frame", "frames"}``."""
        return {
            "track_id": self.id,
            "first_frame": self.first_frame,
            "last_frame": self.last_frame,
            "frames": self.frames,
        }

    def confirm(self, box: Box, score: float, reanchor_iou: float) -> None:
        """A detection ``box`` (a head box) of ``score`` confirmed this track."""
        if self.lost or self.landmarks is None or box_iou(box, self.box) < reanchor_iou:
            self.box = box
        self.score, self.missed, self.lost = float(score), 0, False
        self.confirmed_box = self.box


@dataclass(frozen=True)
class Job:
    """One head to predict on this frame: its track, the face box to crop from, and
    whether the detector found it on this frame."""

    track: Track
    box: Box
    detected: bool


def keypoints_of_landmarks(landmarks: np.ndarray) -> np.ndarray:
    """The detector's five keypoints ``(5, 2)`` from 68 landmarks, in RetinaFace's order
    (image-left eye, image-right eye, nose tip, image-left and image-right mouth corner):
    the eyes' centres (points 36-41 and 42-47), point 30, points 48 and 54."""
    p = np.asarray(landmarks, np.float64)
    return np.stack([p[36:42].mean(0), p[42:48].mean(0), p[30], p[48], p[54]])


def visible_fraction(box: Box, size: tuple[int, int]) -> float:
    """The fraction of ``box``'s area inside a picture of ``size`` ``(W, H)``."""
    x, y, w, h = box
    if w <= 0 or h <= 0:
        return 0.0
    iw = max(0.0, min(x + w, size[0]) - max(x, 0.0))
    ih = max(0.0, min(y + h, size[1]) - max(y, 0.0))
    return iw * ih / (w * h)


def face_box_of_head_box(
    head: Box,
    scale: tuple[float, float] = HEAD_BOX_SCALE,
    shift: tuple[float, float] = HEAD_BOX_SHIFT,
) -> Box:
    """The face box whose :func:`~dad3dheads.data.boxes.face_to_head_box` is ``head``
    (for ``--bbox`` head boxes that seed tracks)."""
    x, y, w, h = head
    fw, fh = w / scale[0], h / scale[1]
    cx = x + w / 2 - shift[0] * fw
    cy = y + h / 2 - shift[1] * fh
    return (cx - fw / 2, cy - fh / 2, fw, fh)


def centre_distance(a: Box, b: Box) -> float:
    """The distance of two boxes' centres in sizes of the larger (its longer side)."""
    d = math.hypot(a[0] + a[2] / 2 - b[0] - b[2] / 2, a[1] + a[3] / 2 - b[1] - b[3] / 2)
    return d / max(a[2], a[3], b[2], b[3], 1e-6)


def _inside(point: tuple[float, float], box: Box) -> bool:
    return box[0] <= point[0] <= box[0] + box[2] and box[1] <= point[1] <= box[1] + box[3]


def _match_cost(box: Box, keypoints: np.ndarray | None, track: Track) -> float:
    """``(1 - IoU) + d + c`` of a detection's head box and a track (module docstring)."""
    cost = 1.0 - box_iou(box, track.box) + min(1.0, centre_distance(box, track.box))
    if keypoints is not None and track.landmarks is not None and not track.lost:
        size = max(box[2], box[3], 1e-6)
        d = np.linalg.norm(np.asarray(keypoints) - keypoints_of_landmarks(track.landmarks), axis=1)
        cost += min(1.0, float(d.mean()) / size)
    return cost


#: ``verify(head box) -> (head box, score)`` of the face found in the region about a track's
#: box, or ``None`` when there is none (:mod:`dad3dheads.video.verify`)
Verifier = Callable[[Box], "tuple[Box, float] | None"]


class Tracker:
    """The tracks of one video (module docstring).

    Per frame: :meth:`needs_detection`; :meth:`plan` with the frame's whole-frame
    detections (or ``None``) and the region verifier gives the :class:`Job` list to
    predict (head boxes); :meth:`observe` takes the predicted 68 landmarks and head boxes
    of those jobs (in order) and returns the jobs kept (a duplicate is dropped).
    """

    def __init__(self, params: TrackerParams | None = None) -> None:
        self.params = params or TrackerParams()
        self.tracks: list[Track] = []
        self.ended: list[Track] = []
        self._next_id = 1
        self._last_detection: int | None = None

    def seed(self, boxes: Sequence[Box], score: float = 1.0) -> None:
        """Start a track for each given head box (``--bbox``), before the first frame; the
        first frame is then predicted from them, not detected."""
        for x, y, w, h in boxes:
            t = self._start((float(x), float(y), float(w), float(h)), score)
            t.confirmed_box = t.box
        if boxes:
            self._last_detection = 0

    def _start(self, box: Box, score: float) -> Track:
        track = Track(id=self._next_id, box=box, score=score, confirmed_box=box)
        self._next_id += 1
        self.tracks.append(track)
        return track

    def needs_detection(self, index: int) -> bool:
        """Whether frame ``index`` gets a whole-frame detection."""
        if self._last_detection is None or not self.tracks:
            return True
        if any(t.missed or t.lost for t in self.tracks):
            return True
        return index - self._last_detection >= self.params.detect_every

    def plan(
        self,
        index: int,
        size: tuple[int, int],
        detections: Sequence[tuple[Box, float, np.ndarray | None]] | None,
        verify: Verifier | None = None,
    ) -> list[Job]:
        """The heads to predict on frame ``index`` of ``size`` ``(W, H)``, given its
        whole-frame detections ``(face box, score, five keypoints or None)`` on a detection
        frame (``None`` otherwise); ``verify`` confirms the other followed heads
        (``TrackerParams.verify``)."""
        p = self.params
        confirmed: set[int] = set()
        if detections is not None:
            self._last_detection = index
            heads = [(face_to_head_box(b), float(s), k) for b, s, k in detections]
            confirmed = self._associate(heads)
        jobs: list[Job] = []
        for t in list(self.tracks):
            refuted = False  # its region was searched and holds no face
            if t.id not in confirmed and not t.lost and verify is not None and p.verify:
                found = verify(t.box)
                if found is not None and self._agrees(found[0], t.box):
                    t.confirm(found[0], found[1], p.reanchor_iou)
                    confirmed.add(t.id)
                else:
                    refuted = True
            if t.id not in confirmed and (detections is not None or refuted):
                t.missed += 1
            if t.missed > p.max_missed:
                self._end(t)
                continue
            if (
                refuted
                and t.confirmed_box is not None
                and centre_distance(t.box, t.confirmed_box) > p.max_drift
            ):
                # slid off its face: not reported; a detection near where it was last
                # confirmed takes it back (the same head), or it ends after max_missed
                t.lost, t.box = True, t.confirmed_box
                continue
            if t.lost and t.id not in confirmed:
                continue
            t.lost = False
            if visible_fraction(t.box, size) < p.min_visible or min(t.box[2:]) < p.min_size:
                t.lost = True
                if detections is None:
                    t.missed += 1  # a detection runs on the next frame to take it back
                continue
            jobs.append(Job(track=t, box=t.box, detected=t.id in confirmed))
        return jobs

    def _agrees(self, box: Box, track_box: Box) -> bool:
        return (
            box_iou(box, track_box) >= self.params.min_iou
            or centre_distance(box, track_box) <= self.params.near
        )

    def _associate(self, detections: list[tuple[Box, float, np.ndarray | None]]) -> set[int]:
        """Match head-box detections to tracks, update the matched, let missed tracks take
        theirs back, start new tracks; the ids of the tracks a detection confirmed."""
        from scipy.optimize import linear_sum_assignment

        p = self.params
        tracks = self.tracks
        matched: set[int] = set()
        used: set[int] = set()
        if tracks and detections:
            cost = np.full((len(detections), len(tracks)), np.inf)
            for i, (box, _, kp) in enumerate(detections):
                for j, t in enumerate(tracks):
                    if self._agrees(box, t.box):
                        cost[i, j] = _match_cost(box, kp, t)
            finite = np.where(np.isfinite(cost), cost, 1e6)
            rows, cols = linear_sum_assignment(finite)
            for i, j in zip(rows, cols, strict=True):
                if not np.isfinite(cost[i, j]):
                    continue
                box, score, _ = detections[i]
                tracks[j].confirm(box, score, p.reanchor_iou)
                matched.add(tracks[j].id)
                used.add(i)
        for i, (box, score, _) in enumerate(detections):
            if i in used:
                continue
            centre = (box[0] + box[2] / 2, box[1] + box[3] / 2)
            if any(box_iou(box, t.box) > 0 or _inside(centre, t.box) for t in tracks):
                continue  # a second box on a head that is already followed
            back = [
                t
                for t in tracks
                if t.id not in matched
                and (t.missed or t.lost)
                and t.confirmed_box is not None
                and centre_distance(box, t.confirmed_box) <= p.near * (1 + t.missed)
            ]
            if back:  # the same head, found again: the nearest missed track takes it
                t = min(back, key=lambda t: centre_distance(box, t.confirmed_box or t.box))
                t.box = box
                t.confirm(box, score, p.reanchor_iou)
                matched.add(t.id)
                continue
            matched.add(self._start(box, float(score)).id)
        return matched

    def observe(
        self,
        index: int,
        jobs: Sequence[Job],
        landmarks: Sequence[np.ndarray],
        boxes: Sequence[Box] | None = None,
    ) -> list[int]:
        """Record each job's predicted 68 landmarks and head box (the predicted mesh's;
        default: the landmarks' face box mapped to a head box) on frame ``index``; returns
        the positions in ``jobs`` of the heads to report (a duplicate of an older track's
        head is dropped and its track ended)."""
        if len(jobs) != len(landmarks) or (boxes is not None and len(boxes) != len(jobs)):
            raise InputError(f"{len(jobs)} jobs but {len(landmarks)} predictions")
        if boxes is None:
            boxes = [face_to_head_box(landmarks_to_face_box(np.asarray(lm))) for lm in landmarks]
        keep: list[int] = []
        p = self.params
        for k in sorted(range(len(jobs)), key=lambda k: jobs[k].track.id):
            if not np.isfinite(boxes[k]).all() or min(boxes[k][2:]) <= 0:
                jobs[k].track.lost = True  # nothing usable: a detection must take it back
                jobs[k].track.missed += 1
                continue
            if any(
                box_iou(boxes[k], boxes[j]) >= p.duplicate_iou
                or centre_distance(boxes[k], boxes[j]) <= p.near / 2
                for j in keep
            ):
                self._end(jobs[k].track)
                continue
            keep.append(k)
        for k in keep:
            t = jobs[k].track
            t.landmarks = np.asarray(landmarks[k], np.float64)
            t.box = tuple(float(v) for v in boxes[k])  # type: ignore[assignment]
            if t.first_frame < 0:
                t.first_frame = index
            t.last_frame = index
            t.frames += 1
        return sorted(keep)

    def _end(self, track: Track) -> None:
        if track in self.tracks:
            self.tracks.remove(track)
            if track.frames:
                self.ended.append(track)

    def summaries(self) -> list[dict[str, int]]:
        """Every track that was reported, ended or not, by id."""
        every = [t for t in self.ended + self.tracks if t.frames]
        return [t.summary() for t in sorted(every, key=lambda t: t.id)]
