"""AFLW's 21-point files as partial 68-point samples with a yaw label."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dad3dheads.data.aflw21 import AFLW21_TO_IBUG68, read_aflw21
from dad3dheads.data.landmarks2d import (
    Landmark2DDataset,
    LandmarkDataError,
    load_landmark_dataset,
    read_landmark_json,
    sample_to_json,
)

SHARED = Path(__file__).resolve().parents[3] / "shared" / "real-faces-aflw"


def _record(name, split="train", yaw=10.0, missing=(), over=False):
    pts = [[float(i), float(2 * i)] for i in range(21)]
    for k in missing:
        pts[k] = None
    return {
        "image": f"images/{name}.jpg",
        "split": split,
        "points_21": pts,
        "yaw_deg": yaw,
        "yaw_over_90": over,
        "source_index": 0,
    }


def _write(tmp_path, records, extra_lines=()):
    from PIL import Image

    (tmp_path / "images").mkdir(exist_ok=True)
    for r in records:
        Image.new("RGB", (120, 120), (90, 80, 70)).save(tmp_path / r["image"])
    path = tmp_path / "annotations.json"
    path.write_text("\n".join([*(json.dumps(r) for r in records), *extra_lines]) + "\n")
    return path


def test_mapped_points_visibility_split_and_yaw(tmp_path):
    path = _write(
        tmp_path,
        [
            _record("a", yaw=-70.0, missing=(0, 12, 14)),
            _record("b", split="val", yaw=100.0, over=True),
        ],
    )
    train = read_aflw21(path, "train")
    assert [s.item_id for s in train] == ["images/a.jpg"]
    a = train[0]
    # the AFLW point k lands on its iBUG index; absent or unmapped points are not visible
    for k, j in AFLW21_TO_IBUG68.items():
        assert a.visible[j] == (k not in (0, 14))
        if a.visible[j]:
            np.testing.assert_allclose(a.landmarks[j], [k, 2 * k])
    assert a.visible.sum() == len(AFLW21_TO_IBUG68) - 2
    assert not a.visible[[0, 16, 33, 62]].any()  # jaw ends, nose base, mouth: never mapped
    assert a.yaw_deg == -70.0 and not a.yaw_beyond_90
    (b,) = read_aflw21(path, "val")
    assert b.yaw_beyond_90 and b.yaw_deg == 100.0
    assert len(load_landmark_dataset("aflw21", path, split="all")) == 2
    # the generic JSON round trip keeps the yaw label and the mask
    back_path = tmp_path / "faces.json"
    back_path.write_text(json.dumps([sample_to_json(s) for s in (a, b)]))
    a2, b2 = read_landmark_json(back_path)
    assert a2.yaw_deg == -70.0 and b2.yaw_beyond_90 and (a2.visible == a.visible).all()
    # the training sample: our yaw is minus the aflw2000 one, in radians
    item = Landmark2DDataset([a2, b2], 64)[0]
    assert item["yaw"].item() == pytest.approx(np.radians(70.0), abs=1e-6)
    assert item["yaw_weight"].item() == 1.0 and item["yaw_beyond"].item() == 0.0
    assert float(item["point_weight"].sum()) == pytest.approx(float(a.visible.sum()))


def test_bad_records_are_refused_with_their_line(tmp_path):
    path = _write(tmp_path, [_record("a")], ['{"image": "images/a.jpg", "points_21": [1]}'])
    with pytest.raises(LandmarkDataError, match=r"annotations.json:2: 'points_21'"):
        read_aflw21(path)
    path = _write(tmp_path, [_record("a", missing=tuple(AFLW21_TO_IBUG68)[1:])])
    with pytest.raises(LandmarkDataError, match="at least 2"):
        read_aflw21(path)
    path = _write(tmp_path, [_record("a")], ["not json"])
    with pytest.raises(LandmarkDataError, match=r":2: not a JSON record"):
        read_aflw21(path)
    path = _write(tmp_path, [_record("a")])
    with pytest.raises(LandmarkDataError, match="no faces in split 'val'"):
        read_aflw21(path, "val")
    with pytest.raises(ValueError, match="only chosen with --protocol aflw21"):
        load_landmark_dataset("generic", path, split="val")


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/real-faces-aflw is not on this machine")
def test_the_shared_aflw_set_reads_whole():
    path = SHARED / "annotations.json"
    val = read_aflw21(path, "val")
    train = read_aflw21(path, "train")
    assert len(val) == 1200 and len(train) == 17240
    yaws = np.abs([s.yaw_deg for s in val])
    assert [int(((yaws >= lo) & (yaws < hi)).sum()) for lo, hi in ((0, 30), (30, 60))] == [400, 400]
    assert sum(s.yaw_beyond_90 for s in train) == 749
