"""``dad3d benchmark landmarks --stability K``'s numbers (inference/stability.py), on a
stand-in predictor whose poses are known: the mirror's error and the jitter's spread."""

from types import SimpleNamespace

import numpy as np
import pytest

from dad3dheads.geometry.euler import euler_to_matrix
from dad3dheads.inference.stability import (
    aflw_euler_deg,
    jitter_boxes,
    mirror_rotation,
    pose_stability,
    stability_summary,
)


def _R(pitch, yaw, roll):
    import torch

    a = torch.deg2rad(torch.tensor([pitch, yaw, roll], dtype=torch.float64))
    return euler_to_matrix(a, "aflw2000").numpy()


class _Stand:
    """``predict_many`` answering each (image, boxes) with heads of the given rotations:
    the mirrored image's head turned by ``mirror_yaw_error`` more than the mirror of the
    original, the jittered boxes' heads at ``jitter_yaws``."""

    def __init__(self, R, mirror_yaw_error, jitter_yaws):
        self.R, self.err, self.jitter = R, mirror_yaw_error, jitter_yaws
        self.calls = []

    def predict_many(self, images, boxes):
        self.calls.append((len(images), [len(b) for b in boxes]))
        if len(self.calls) == 1:  # the mirrored images, one box each
            p, y, r = aflw_euler_deg(mirror_rotation(self.R)).values()
            return [SimpleNamespace(heads=[_head(_R(p, y + self.err, r))]) for _ in images]
        heads = [_head(_R(0.0, yaw, 0.0)) for yaw in self.jitter]
        return [SimpleNamespace(heads=heads) for _ in images]


def _head(R):
    return SimpleNamespace(bbox=(40.0, 30.0, 70.0, 80.0), R=R)


def test_mirror_rotation_turns_yaw_and_roll_and_keeps_pitch():
    got = aflw_euler_deg(mirror_rotation(_R(10.0, 25.0, -5.0)))
    assert got == pytest.approx({"pitch": 10.0, "yaw": -25.0, "roll": 5.0})


def test_pose_stability_measures_the_mirror_error_and_the_jitter_spread():
    R = _R(0.0, 20.0, 0.0)
    stand = _Stand(R, mirror_yaw_error=3.0, jitter_yaws=(22.0, 18.0))
    image = np.zeros((120, 160, 3), np.uint8)
    rows = pose_stability(
        stand, [image, image], [_head(R), None], 2, np.random.default_rng(0), lambda h: h.R
    )
    assert stand.calls == [(1, [1]), (1, [2])]  # the face found only, K = 2 boxes
    (row,) = rows
    assert row["mirror_yaw"] == pytest.approx(3.0)
    assert row["mirror_pitch"] == pytest.approx(0.0, abs=1e-9)
    assert row["jitter_yaw_sd"] == pytest.approx(np.std([20.0, 22.0, 18.0]))
    summary = stability_summary(rows, 2)
    assert summary["faces"] == 1.0 and summary["mean mirror_yaw"] == pytest.approx(3.0)
    assert pose_stability(stand, [image], [None], 2, np.random.default_rng(0), id) == []


def test_jitter_boxes_stay_within_7_percent():
    boxes = jitter_boxes((100.0, 50.0, 80.0, 60.0), 50, np.random.default_rng(1))
    assert len(boxes) == 50
    for x, y, w, h in boxes:
        assert 80 * 0.93 <= w <= 80 * 1.07 and w / h == pytest.approx(80 / 60)
        assert abs(x + w / 2 - 140.0) <= 0.07 * 80 + 1e-9
        assert abs(y + h / 2 - 80.0) <= 0.07 * 60 + 1e-9
