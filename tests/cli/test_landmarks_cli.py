"""``dad3d dataset import-landmarks`` and ``dad3d benchmark landmarks`` end to end, on the
public-domain astronaut photo (one face) and a photo without a face."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image

from dad3dheads.cli.main import main


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    from skimage import data as skdata

    from dad3dheads.inference import Predictor

    d = tmp_path_factory.mktemp("photos")
    Image.fromarray(skdata.astronaut()).save(d / "astronaut.png")
    Image.fromarray(skdata.coffee()).save(d / "coffee.png")
    (head,) = Predictor.load().predict(skdata.astronaut()).heads
    return d, head.landmarks_68


def test_benchmark_landmarks_scores_detects_and_counts_misses(photos, tmp_path, capsys):
    d, pred = photos
    offset = np.array([3.0, 4.0])
    gt = pred + offset  # every point 5 px from what predict gives
    fake = np.stack([np.linspace(150, 250, 68), np.linspace(120, 230, 68)], 1)  # no face there
    entries = [
        {"image": "astronaut.png", "landmarks_68": gt.tolist()},
        {"image": "coffee.png", "landmarks_68": fake.tolist()},
    ]
    gt_file = d / "gt.json"
    gt_file.write_text(json.dumps(entries))
    out = tmp_path / "bench"
    assert (
        main(["benchmark", "landmarks", "--gt", str(gt_file), "--out", str(out), "--no-progress"])
        == 0
    )
    res = json.loads((out / "results.json").read_text())
    assert res["counts"]["samples"] == 2 and res["counts"]["missed"] == 1
    lo, hi = gt.min(0), gt.max(0)
    want = 100 * 5.0 / math.sqrt(float(np.prod(hi - lo)))
    assert res["overall"]["nme68"] == pytest.approx(want, rel=1e-4)
    assert res["overall"]["nme51"] == pytest.approx(want, rel=1e-4)
    assert res["settings"]["reference_pose"].startswith("fit")
    assert res["overall"]["pose_samples"] == 1 and res["overall"]["pose_mae"] < 15
    rows = (out / "per_sample.csv").read_text().splitlines()
    assert len(rows) == 3 and "coffee.png,,False" in rows[2]
    # the GT box instead of detection: nothing missed
    out2 = tmp_path / "bench_box"
    args = ["benchmark", "landmarks", "--gt", str(gt_file), "--out", str(out2), "--gt-box"]
    assert main([*args, "--no-progress", "--no-flip", "--shift", "0"]) == 0
    res2 = json.loads((out2 / "results.json").read_text())
    assert res2["counts"]["missed"] == 0 and res2["settings"]["boxes"] == "from the GT landmarks"


def test_import_landmarks_adds_detector_boxes(photos, tmp_path, capsys):
    d, pred = photos
    pts = tmp_path / "pts"
    pts.mkdir()
    from dad3dheads.data.landmarks2d import read_landmark_json, write_pts

    for name, lm in (("astronaut", pred), ("coffee", pred * 0.3 + 10)):
        Image.open(d / f"{name}.png").save(pts / f"{name}.jpg")
        write_pts(pts / f"{name}.pts", lm)
    out = tmp_path / "faces.json"
    args = [
        "dataset",
        "import-landmarks",
        "--protocol",
        "ibug",
        "--gt",
        str(pts),
        "--out",
        str(out),
    ]
    assert main([*args, "--no-progress"]) == 0
    assert "2 faces, 1 detected, 1 missed" in capsys.readouterr().out
    a, c = read_landmark_json(out)
    assert a.box_source == "detector" and c.box_source == "landmarks"
    assert np.allclose(a.landmarks, pred, atol=1e-3)  # the .pts round trip
    x, _, w, _ = a.face_box
    assert x < pred[:, 0].min() + 10 and x + w > pred[:, 0].max() - 10
    before = out.read_bytes()
    assert main(["dataset", "import-landmarks", "--gt", str(out), "--out", str(out)]) == 1
    assert "would overwrite the ground truth" in capsys.readouterr().err
    assert out.read_bytes() == before
