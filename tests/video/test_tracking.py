"""The tracker without a network: faces as 68 points moved by hand, detections as their
boxes. Ids stay with heads, new heads get new ids, a head that leaves ends after K missed
frames and its id is never reused; the detector runs every N frames or when a head is lost."""

from __future__ import annotations

import numpy as np
import pytest

from dad3dheads.data.boxes import box_iou, face_to_head_box, landmarks_to_face_box
from dad3dheads.errors import InputError
from dad3dheads.video.tracking import (
    Tracker,
    TrackerParams,
    face_box_of_head_box,
    keypoints_of_landmarks,
    visible_fraction,
)

SIZE = (640, 480)
#: a face's 68 points about the origin, about 100 px wide
TEMPLATE = np.random.default_rng(0).uniform(-50, 50, (68, 2))


def face(cx: float, cy: float) -> np.ndarray:
    return TEMPLATE + np.array([cx, cy])


def detection(points: np.ndarray, score: float = 0.99):
    return (landmarks_to_face_box(points), score, keypoints_of_landmarks(points))


def step(tracker: Tracker, index: int, heads: list[np.ndarray], *, detector_sees=None):
    """One frame: the detector (when asked for) finds ``detector_sees`` (default every head
    in the picture); the 'network' returns the true points of the head at each job's box.
    Returns {track id: detected} of the heads reported, and whether it detected."""
    visible = [h for h in heads if visible_fraction(landmarks_to_face_box(h), SIZE) > 0.5]
    sees = visible if detector_sees is None else detector_sees
    detect = tracker.needs_detection(index)
    jobs = tracker.plan(index, SIZE, [detection(h) for h in sees] if detect else None)
    found = []
    for j in jobs:
        c = np.array([j.box[0] + j.box[2] / 2, j.box[1] + j.box[3] / 2])
        near = min(heads, key=lambda h: np.linalg.norm(h.mean(0) - c))
        # no head there: a network still draws a face in the crop, about where it was
        found.append(near if np.linalg.norm(near.mean(0) - c) < j.box[2] else face(*c))
    keep = tracker.observe(index, jobs, found)
    return {jobs[k].track.id: jobs[k].detected for k in keep}, detect


def test_detects_every_n_frames_and_follows_in_between():
    tracker = Tracker(TrackerParams(detect_every=4))
    detected = []
    for i in range(12):
        ids, d = step(tracker, i, [face(200 + 3 * i, 240)])
        assert list(ids) == [1]
        detected.append(d)
    assert detected == [i % 4 == 0 for i in range(12)]


def test_a_head_entering_gets_a_new_id_and_both_keep_theirs():
    tracker = Tracker(TrackerParams(detect_every=3))
    seen = []
    for i in range(30):
        heads = [face(150, 240)]
        if i >= 10:
            heads.append(face(max(450.0, 700 - 20 * (i - 10)), 250))  # slides in from the right
        seen.append(step(tracker, i, heads)[0])
    assert all(1 in s for s in seen)
    assert set().union(*seen) == {1, 2} and all(2 in s for s in seen[25:])
    first_b = min(i for i, s in enumerate(seen) if 2 in s)
    assert 10 < first_b < 20


def walk_out_and_back(i: int, leave: int, away: int) -> float:
    """B's x: at 450, walking right out of the picture from frame ``leave`` (40 px a
    frame), ``away`` frames beyond x = 800, then walking back in."""
    out_at = leave + (800 - 450) // 40
    if i < leave:
        return 450.0
    if i < out_at:
        return 450.0 + 40 * (i - leave)
    if i < out_at + away:
        return 800.0
    return max(450.0, 800.0 - 40 * (i - out_at - away))


def test_a_head_that_leaves_ends_after_k_missed_frames_and_its_id_is_not_reused():
    K = 4
    tracker = Tracker(TrackerParams(detect_every=5, max_missed=K))
    seen = []
    for i in range(50):
        seen.append(step(tracker, i, [face(150, 240), face(walk_out_and_back(i, 10, 15), 240)])[0])
    assert all(1 in s for s in seen)
    gone = [i for i, s in enumerate(seen) if 2 not in s and 3 not in s]
    assert all(2 in s for s in seen[: gone[0]]) and 12 <= gone[0] <= 19
    back = gone[-1] + 1
    assert all(3 in s for s in seen[back:])  # a new id: the old track had ended
    assert [t["track_id"] for t in tracker.summaries()] == [1, 2, 3]


def test_a_head_back_within_k_frames_keeps_its_id():
    tracker = Tracker(TrackerParams(detect_every=5, max_missed=10))
    seen = []
    for i in range(40):
        seen.append(step(tracker, i, [face(150, 240), face(walk_out_and_back(i, 10, 1), 240)])[0])
    assert any(2 not in s for s in seen[10:30])  # it was out of the picture for a while
    assert all(2 in s for s in seen[30:]) and set().union(*seen) == {1, 2}


def test_a_head_the_detector_misses_is_followed_then_ends():
    tracker = Tracker(TrackerParams(detect_every=2, max_missed=3))
    seen = [step(tracker, 0, [face(300, 240)])[0]]
    # in the picture, but the detector no longer finds it: followed, marked undetected,
    # for 3 missed frames (a detection on each, since a track is missing); then it ends
    for i in range(1, 8):
        seen.append(step(tracker, i, [face(300, 240)], detector_sees=[])[0])
    assert seen[0] == {1: True}
    assert seen[1] == {1: False}  # followed by its landmarks (no detection on this frame)
    assert seen[2:5] == [{1: False}] * 3 and seen[5:] == [{}] * 3


def test_two_tracks_on_one_head_become_one():
    tracker = Tracker()
    tracker.seed([landmarks_to_face_box(face(300, 240)), (305, 190, 100, 110)])
    ids, detected = step(tracker, 0, [face(300, 240)])
    assert not detected and list(ids) == [1]


def test_head_boxes_map_back_to_face_boxes_and_params_are_checked():
    box = (100.0, 120.0, 80.0, 90.0)
    np.testing.assert_allclose(face_to_head_box(face_box_of_head_box(box)), box)
    assert visible_fraction((-50, 0, 100, 100), SIZE) == pytest.approx(0.5)
    with pytest.raises(InputError, match="detect_every"):
        TrackerParams(detect_every=0)


def test_the_command_lines_defaults_are_the_trackers():
    from dad3dheads.cli.predict_video import DETECT_EVERY, MAX_MISSED, VIDEO_SUFFIXES
    from dad3dheads.video import VIDEO_SUFFIXES as SUFFIXES

    assert (TrackerParams().detect_every, TrackerParams().max_missed) == (DETECT_EVERY, MAX_MISSED)
    assert VIDEO_SUFFIXES == SUFFIXES


# ---------------------------------------------------------------- verified tracks (issue 37)
def test_a_track_that_drifts_off_its_face_ends_and_the_face_keeps_its_id():
    """Real footage: a followed 'head' drifts onto the ceiling. Nothing there confirms it,
    so it is missed; the whole-frame detector (running while a track is missed) finds the
    face again, which the drifted track takes back: one id, never two heads."""
    tracker = Tracker(TrackerParams(detect_every=5, max_missed=6))
    real = face(300, 240)
    ids, _ = step(tracker, 0, [real])
    assert ids == {1: True}
    no_face = lambda box: None  # noqa: E731  (the region holds no face)
    seen = []
    real_box = face_to_head_box(landmarks_to_face_box(real))
    for i in range(1, 12):
        jobs = tracker.plan(i, SIZE, None if i < 4 else [detection(real)], no_face)
        # the 'network' reads the face in a crop on it; on frames 1-3 it drew it 60 px
        # higher each frame: off the head, onto the ceiling
        drawn = [
            real if i >= 4 and box_iou(j.box, real_box) > 0.5 else face(300, 240 - 60 * min(i, 3))
            for j in jobs
        ]
        keep = tracker.observe(i, jobs, drawn)
        seen.append(sorted(jobs[k].track.id for k in keep))
    assert all(s in ([1], []) for s in seen) and [1] in seen[3:]
    assert [t["track_id"] for t in tracker.summaries()] == [1]


def test_an_unconfirmed_track_ends_after_max_missed_frames():
    tracker = Tracker(TrackerParams(detect_every=100, max_missed=3))
    step(tracker, 0, [face(300, 240)])
    alive = []
    for i in range(1, 8):
        jobs = tracker.plan(i, SIZE, [] if tracker.needs_detection(i) else None, lambda b: None)
        tracker.observe(i, jobs, [face(300, 240) for _ in jobs])
        alive.append(len(jobs))
    assert alive == [1, 1, 1, 0, 0, 0, 0]


def test_region_confirmation_keeps_a_track_without_whole_frame_detections():
    tracker = Tracker(TrackerParams(detect_every=100, max_missed=2))
    step(tracker, 0, [face(300, 240)])
    for i in range(1, 30):
        jobs = tracker.plan(i, SIZE, None, lambda b: (b, 0.6))
        assert [j.track.id for j in jobs] == [1] and jobs[0].detected
        tracker.observe(i, jobs, [face(300, 240)])
    assert tracker.tracks[0].missed == 0 and not tracker.needs_detection(30)


def test_a_detection_on_a_followed_head_never_starts_a_second_track():
    """A detection that matches poorly (a profile's box, shifted and smaller) but lies on
    the followed head is dropped, not a new head."""
    tracker = Tracker()
    step(tracker, 0, [face(300, 240)])
    (tx, ty, tw, th) = tracker.tracks[0].box
    off = ((tx + 0.55 * tw, ty + 0.3 * th, 0.3 * tw, 0.3 * th), 0.95, None)
    jobs = tracker.plan(1, SIZE, [off])
    assert [j.track.id for j in jobs] == [1] and len(tracker.tracks) == 1


def test_two_heads_side_by_side_stay_two():
    tracker = Tracker()
    for i in range(10):
        ids, _ = step(tracker, i, [face(150, 240), face(450, 240)])
        assert sorted(ids) == [1, 2]


# ------------------------------------------------------------------- pose continuity
def _yaw(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])


def test_a_flip_to_the_mirror_profile_is_repaired_and_a_real_turn_is_not():
    from dad3dheads.video.smoothing import PoseContinuity, rotation_angle_deg

    check = PoseContinuity(max_held=3)
    dt = 1 / 30
    assert check.check(0.0, _yaw(80.0))[1] is None
    R, how = check.check(dt, _yaw(-78.0))  # the other profile: 158 degrees in 33 ms
    assert how == "mirror" and rotation_angle_deg(R, _yaw(78.0)) < 1e-6
    # the network reads the wrong side for a whole profile (longer than max_held): every
    # frame is repaired, a continuous mirror is not given up
    for k in range(2, 14):
        R, how = check.check(k * dt, _yaw(-78.0 + 0.5 * k))
        assert how == "mirror" and rotation_angle_deg(R, _yaw(78.0 - 0.5 * k)) < 1e-6
    check = PoseContinuity(max_held=3)
    check.check(0.0, _yaw(80.0))
    check.check(dt, _yaw(78.0))
    assert check.check(2 * dt, _yaw(70.0))[1] is None  # 8 degrees a frame: a real turn
    R, how = check.check(3 * dt, _yaw(70.0) @ np.diag([1.0, -1.0, -1.0]))  # 180 degrees
    assert how == "held" and rotation_angle_deg(R, _yaw(70.0)) < 1e-6
    for k in range(4, 6):
        assert check.check(k * dt, _yaw(-170.0))[1] == "held"
    # after max_held faults in a row the frame's own rotation is accepted again
    assert check.check(6 * dt, _yaw(-170.0))[1] is None


def test_an_unconfirmed_track_that_slides_away_is_dropped_at_once_one_that_stays_is_kept():
    """A profile the detector cannot find stays where it was confirmed: followed. A track
    whose region holds no face and that slides away is not reported from then on."""
    for slide in (0.0, 40.0):
        tracker = Tracker(TrackerParams(detect_every=100, max_missed=50))
        step(tracker, 0, [face(300, 240)])
        alive = []
        for i in range(1, 9):
            det = [] if tracker.needs_detection(i) else None
            jobs = tracker.plan(i, SIZE, det, lambda b: None)  # the detector finds nothing
            tracker.observe(i, jobs, [face(300 + slide * i, 240) for _ in jobs])
            alive.append(len(jobs))
        if slide == 0:
            assert alive == [1] * 8
        else:
            gone = alive.index(0)
            assert 2 <= gone <= 5 and not any(alive[gone:]), alive
