"""The real-photo landmark benchmark: readers of fabricated native files, hand-checked NMEs
and pose errors, misses, the +-99 deg filter, the report files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dad3dheads.benchmark.landmarks import (
    LandmarkPrediction,
    angle_difference_deg,
    landmark_nme,
    score_landmarks,
    write_landmark_report,
)
from dad3dheads.data.landmarks2d import (
    LandmarkDataError,
    LandmarkSample,
    load_landmark_dataset,
    read_aflw2000_mat,
    read_landmark_json,
    read_pts,
    write_pts,
)


def _square_face() -> np.ndarray:
    """68 points spanning the box [0, 100] x [0, 100], outer eye corners 50 px apart."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(10, 90, (68, 2))
    pts[0], pts[16] = (0.0, 0.0), (100.0, 100.0)
    pts[36], pts[45] = (25.0, 40.0), (75.0, 40.0)
    return pts


def test_pts_reader_converts_one_based_centres(tmp_path):
    lines = ["version: 1", "n_points:  68", "{"]
    lines += [f"{i + 1}.5 {2 * i + 1}.25" for i in range(68)] + ["}"]
    path = tmp_path / "a.pts"
    path.write_text("\n".join(lines) + "\n")
    pts = read_pts(path)
    assert pts.shape == (68, 2)
    assert pts[0].tolist() == [1.0, 0.75]  # 1.5 - 0.5, 1.25 - 0.5
    assert pts[67].tolist() == [68.0, 134.75]
    write_pts(tmp_path / "b.pts", pts)
    assert np.allclose(read_pts(tmp_path / "b.pts"), pts)


def test_pts_reader_names_the_file_on_bad_input(tmp_path):
    p = tmp_path / "short.pts"
    p.write_text("version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n}\n")
    with pytest.raises(LandmarkDataError, match=r"short\.pts.*68 points"):
        read_pts(p)
    q = tmp_path / "liar.pts"
    q.write_text("version: 1\nn_points: 68\n{\n1 2\n}\n")
    with pytest.raises(LandmarkDataError, match=r"liar\.pts: n_points is 68 but 1"):
        read_pts(q)
    r = tmp_path / "nobrace.pts"
    r.write_text("1 2\n")
    with pytest.raises(LandmarkDataError, match=r"nobrace\.pts"):
        read_pts(r)


def test_ibug_folder_pairs_images_and_points(tmp_path):
    from PIL import Image

    for name in ("x", "y"):
        Image.new("RGB", (20, 20)).save(tmp_path / f"{name}.jpg")
        write_pts(tmp_path / f"{name}.pts", _square_face())
    samples = load_landmark_dataset("ibug", tmp_path)
    assert [s.item_id for s in samples] == ["x", "y"]
    (tmp_path / "z.pts").write_text((tmp_path / "x.pts").read_text())
    with pytest.raises(LandmarkDataError, match=r"z\.pts: no image"):
        load_landmark_dataset("ibug", tmp_path)


def test_aflw2000_mat_reader(tmp_path):
    import scipy.io
    from PIL import Image

    pts = _square_face()
    pt3d = np.vstack([pts.T, np.zeros((1, 68))])
    pose = np.array([[0.1, -0.5, 0.2, 0, 0, 0, 1.0]])  # pitch, yaw, roll (radians), ...
    scipy.io.savemat(tmp_path / "image00002.mat", {"pt3d_68": pt3d, "Pose_Para": pose})
    Image.new("RGB", (450, 450)).save(tmp_path / "image00002.jpg")
    got, deg = read_aflw2000_mat(tmp_path / "image00002.mat")
    assert np.allclose(got, pts)
    assert deg == pytest.approx(
        {"pitch": math.degrees(0.1), "yaw": math.degrees(-0.5), "roll": math.degrees(0.2)}
    )
    samples = load_landmark_dataset("aflw2000-3d", tmp_path)
    assert samples[0].item_id == "image00002" and samples[0].pose_deg["yaw"] == pytest.approx(
        math.degrees(-0.5)
    )
    scipy.io.savemat(tmp_path / "bad.mat", {"pt2d": np.zeros((2, 21))})
    with pytest.raises(LandmarkDataError, match=r"bad\.mat: an AFLW2000-3D \.mat needs pt3d_68"):
        read_aflw2000_mat(tmp_path / "bad.mat")


def test_json_reader_checks_paths_ids_and_shapes(tmp_path):
    (tmp_path / "img").mkdir()
    entry = {"image": "img/a.jpg", "landmarks_68": _square_face().tolist()}
    f = tmp_path / "gt.json"
    f.write_text(json.dumps([entry]))
    (s,) = read_landmark_json(f)
    assert s.image == (tmp_path / "img" / "a.jpg").resolve() and s.face_box is None
    f.write_text(json.dumps([entry, entry]))
    with pytest.raises(LandmarkDataError, match="duplicate id"):
        read_landmark_json(f)
    f.write_text(json.dumps([{**entry, "image": "../../etc/passwd"}]))
    with pytest.raises(LandmarkDataError, match="outside"):
        read_landmark_json(f)
    f.write_text(json.dumps([{**entry, "landmarks_68": [[0, 0]] * 5}]))
    with pytest.raises(LandmarkDataError, match=r"gt\.json \[0\]: expected 68"):
        read_landmark_json(f)
    f.write_text(json.dumps([{**entry, "face_box": [0, 0, -1, 4]}]))
    with pytest.raises(LandmarkDataError, match="face_box"):
        read_landmark_json(f)


def test_nme_hand_checked():
    gt = _square_face()
    pred = gt + np.array([3.0, 4.0])  # every point 5 px off
    e = landmark_nme(pred, gt)
    assert e["nme68"] == pytest.approx(5.0)  # 5 / sqrt(100 * 100) * 100
    assert e["nme51"] == pytest.approx(5.0)
    assert e["nme68_io"] == pytest.approx(10.0)  # 5 / 50 * 100
    pred2 = gt.copy()
    pred2[:17] += 10.0  # only the jaw line is off: the inner 51 are exact
    e2 = landmark_nme(pred2, gt)
    assert e2["nme51"] == 0.0
    assert e2["nme68"] == pytest.approx(17 * math.hypot(10, 10) / 68)
    vis = np.ones(68, bool)
    vis[:17] = False
    assert landmark_nme(pred2, gt, vis)["nme68"] == 0.0


def test_angle_difference_wraps():
    assert angle_difference_deg(179.0, -179.0) == pytest.approx(-2.0)
    assert angle_difference_deg(-170.0, 170.0) == pytest.approx(20.0)


def test_scoring_counts_misses_filters_poses_and_bands(tmp_path):
    gt = _square_face()
    samples = [
        LandmarkSample("a", tmp_path / "a.jpg", gt, pose_deg={"pitch": 5, "yaw": 10, "roll": 0}),
        LandmarkSample("b", tmp_path / "b.jpg", gt, pose_deg={"pitch": 0, "yaw": 45, "roll": 0}),
        LandmarkSample("c", tmp_path / "c.jpg", gt, pose_deg={"pitch": 0, "yaw": 120, "roll": 0}),
        LandmarkSample("d", tmp_path / "d.jpg", gt, pose_deg={"pitch": 0, "yaw": 70, "roll": 0}),
    ]
    preds = [
        LandmarkPrediction(gt + np.array([3.0, 4.0]), {"pitch": 7, "yaw": 13, "roll": -1}),
        LandmarkPrediction(gt, {"pitch": 0, "yaw": 40, "roll": 0}),
        LandmarkPrediction(gt, {"pitch": 0, "yaw": 100, "roll": 0}),
        None,  # missed
    ]
    res = score_landmarks(samples, preds)
    c = res.counts
    assert (c["samples"], c["detected"], c["missed"]) == (4, 3, 1)
    assert c["pose_beyond_limit"] == 1 and c["pose_scored"] == 2
    o = res.overall
    assert o["nme68"] == pytest.approx(5.0 / 3)
    assert o["yaw_mae"] == pytest.approx((3 + 5) / 2)
    assert o["pitch_mae"] == pytest.approx((2 + 0) / 2)
    assert o["pose_mae"] == pytest.approx((4 + 1 + 0.5) / 3)
    assert res.bands["0-30"]["samples"] == 1 and res.bands["30-60"]["samples"] == 1
    assert res.bands["60-90"]["samples"] == 2 and res.bands["60-90"]["detected"] == 1
    assert res.bands["60-90"]["pose_samples"] == 0
    paths = write_landmark_report(res, tmp_path / "out")
    names = sorted(p.name for p in paths)
    assert names == ["ced.png", "per_sample.csv", "results.json", "tables.md", "yaw_bands.png"]
    saved = json.loads((tmp_path / "out" / "results.json").read_text())
    assert saved["counts"]["missed"] == 1
    assert "* d" in (tmp_path / "out" / "tables.md").read_text()
    with pytest.raises(ValueError, match="4 samples but 3"):
        score_landmarks(samples, preds[:3])


def test_aflw2000_pose_round_trip_and_sign():
    """Pose_Para degrees -> the vision-frame matrix -> the benchmark's angles, unchanged; and
    a face turned toward image right (dad3d yaw +30) has AFLW2000-3D yaw -30."""
    import torch

    from dad3dheads.geometry import euler_to_matrix
    from dad3dheads.inference.stability import aflw_euler_deg as _euler

    for p, y, r in [(10.0, -35.0, 5.0), (-20.0, 80.0, -12.0), (0.0, 0.0, 0.0)]:
        R = euler_to_matrix(torch.deg2rad(torch.tensor([p, y, r], dtype=torch.float64)), "aflw2000")
        got = _euler(R.numpy())
        assert got == pytest.approx({"pitch": p, "yaw": y, "roll": r}, abs=1e-9)
    R = euler_to_matrix(torch.deg2rad(torch.tensor([30.0, 0.0, 0.0], dtype=torch.float64)), "dad3d")
    assert _euler(R.numpy())["yaw"] == pytest.approx(-30.0)


def test_partial_faces_use_the_box_of_their_points_and_score_yaw_alone(tmp_path):
    gt = _square_face()
    vis = np.zeros(68, bool)
    vis[[36, 45, 30, 8]] = True
    pts = gt.copy()
    pts[36], pts[45], pts[30], pts[8] = (0, 0), (40, 0), (20, 10), (20, 90)  # box 40 x 90
    pred = pts + np.array([3.0, 4.0])
    pred[~vis] = 1e6  # points the face does not have are never looked at
    assert landmark_nme(pred, pts, vis)["nme68"] == pytest.approx(100 * 5 / 60)
    assert landmark_nme(pred, pts, vis)["nme68_io"] == pytest.approx(100 * 5 / 40)
    # a profile without its far eye corner has no inter-ocular NME (it was divided
    # by the 0 px distance of two unmarked points: 1e13 %)
    profile = vis.copy()
    profile[45] = False
    unmarked = pts.copy()
    unmarked[45] = unmarked[36]
    e = landmark_nme(pred, unmarked, profile)
    assert e["nme68"] == pytest.approx(100 * 5 / math.sqrt(20 * 90))
    assert math.isnan(e["nme68_io"]) and math.isnan(e["nme51_io"])
    samples = [
        LandmarkSample("a", tmp_path / "a.jpg", pts, visible=vis, yaw_deg=-70.0),
        LandmarkSample("b", tmp_path / "b.jpg", pts, visible=vis, yaw_deg=100, yaw_beyond_90=True),
        LandmarkSample("c", tmp_path / "c.jpg", pts, visible=vis, yaw_deg=10.0),
    ]
    preds = [
        LandmarkPrediction(pred, {"pitch": 3, "yaw": -60, "roll": 1}),
        LandmarkPrediction(pred, {"pitch": 0, "yaw": 50, "roll": 0}),
        LandmarkPrediction(pred, {"pitch": 0, "yaw": 12, "roll": 0}),
    ]
    res = score_landmarks(samples, preds)
    assert res.bands["60-90"]["samples"] == 2 and res.bands["0-30"]["samples"] == 1
    assert res.bands["60-90"]["yaw_mae"] == pytest.approx(10.0)  # b: a lower bound, not scored
    assert res.overall["yaw_mae"] == pytest.approx(6.0)
    assert res.overall["pitch_mae"] is None and res.overall["pose_mae"] is None
    assert res.counts["pose_scored"] == 0
