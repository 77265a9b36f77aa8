"""BIWI: the convention by round trip and against independent formulas; the readers of the
native layout and the pre-cropped .npz; scores of known rotation offsets."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dad3dheads.errors import InputError
from dad3dheads.evaluations.biwi import (
    angles_to_biwi_matrix,
    biwi_matrix_to_angles,
    biwi_matrix_to_rotation,
    read_biwi,
    read_calibration,
    read_pose_txt,
    rotation_to_biwi_matrix,
)
from dad3dheads.evaluations.biwi_score import read_biwi_predictions, score_biwi
from dad3dheads.geometry import FLIP
from tests.evaluations.fabricate import (
    biwi_predictions,
    rotation,
    write_biwi_native,
    write_biwi_npz,
)


def _angles(n: int, seed: int = 0, limit: float = 60.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-limit, limit, size=(n, 3))


def test_angles_round_trip_and_match_the_protocol_formulas():
    a = _angles(200)
    M = angles_to_biwi_matrix(a)
    np.testing.assert_allclose(biwi_matrix_to_angles(M), a, atol=1e-9)
    # the protocol's formulas, evaluated by SciPy: M^T = Rz(-roll) Ry(-yaw) Rx(pitch)
    zyx = Rotation.from_matrix(np.swapaxes(M, -1, -2)).as_euler("ZYX", degrees=True)
    np.testing.assert_allclose(np.stack([zyx[:, 2], -zyx[:, 1], -zyx[:, 0]], 1), a, atol=1e-9)
    # the vision-frame rotation and back
    R = biwi_matrix_to_rotation(M)
    np.testing.assert_allclose(rotation_to_biwi_matrix(R), M, atol=1e-12)


def test_a_frontal_head_is_zero_and_biwi_angles_equal_aflw2000_angles():
    import torch

    from dad3dheads.geometry import euler_to_matrix, matrix_to_euler

    np.testing.assert_allclose(biwi_matrix_to_angles(rotation_to_biwi_matrix(FLIP)), 0, atol=1e-12)
    a = _angles(50, 1)  # (pitch, yaw, roll), degrees
    R = euler_to_matrix(torch.tensor(np.radians(a)), "aflw2000").numpy()
    np.testing.assert_allclose(biwi_matrix_to_angles(rotation_to_biwi_matrix(R)), a, atol=1e-9)
    back = np.degrees(
        matrix_to_euler(
            torch.tensor(biwi_matrix_to_rotation(angles_to_biwi_matrix(a))), "aflw2000"
        ).numpy()
    )
    np.testing.assert_allclose(back, a, atol=1e-9)


def test_native_reader(tmp_path):
    gt = {"01/frame_00003": np.array([10.0, -20.0, 5.0]), "02/frame_00010": np.array([0, 30.0, 0])}
    hpdb = write_biwi_native(tmp_path, gt)
    ds = read_biwi(tmp_path)  # found two levels down
    assert ds.kind == "native" and ds.source == hpdb
    assert [s.id for s in ds.samples] == list(gt)
    for s in ds.samples:
        np.testing.assert_allclose(biwi_matrix_to_angles(s.matrix), gt[s.id], atol=1e-4)
        assert s.image.name.endswith("_rgb.png") and s.centre is not None
    assert ds.calibration["01"].focal == pytest.approx(517.679)
    _, centre = read_pose_txt(hpdb / "01" / "frame_00003_pose.txt")
    np.testing.assert_allclose(centre, [43.4, -30.7, 906.8])
    cal = read_calibration(hpdb / "01" / "rgb.cal")
    assert cal.K[1, 2] == pytest.approx(240.5) and cal.translation[0] == pytest.approx(-24.0198)


def test_reader_refusals(tmp_path):
    with pytest.raises(InputError, match="not a BIWI copy"):
        read_biwi(tmp_path)
    (tmp_path / "frame_00001_pose.txt").write_text("1 0 0\n0 1 0\n\n0 0 0\n")
    with pytest.raises(InputError, match=r"frame_00001_pose\.txt: expected a BIWI pose file"):
        read_pose_txt(tmp_path / "frame_00001_pose.txt")
    (tmp_path / "bad_pose.txt").write_text("1 0 0\n0 1 0\n0 0 -1\n\n0 0 0\n")
    with pytest.raises(InputError, match="not a rotation"):
        read_pose_txt(tmp_path / "bad_pose.txt")
    np.savez(tmp_path / "x.npz", image=np.zeros((2, 4, 4, 3)), pose=np.zeros((3, 3)))
    with pytest.raises(InputError, match=r"x\.npz: 'pose' must be \(N, 3\) with one row per image"):
        read_biwi(tmp_path / "x.npz")


def _offset_predictions(samples, d_angles):
    """Predictions whose BIWI angles are the ground truth's plus ``d_angles``."""
    out = {}
    for s in samples:
        a = biwi_matrix_to_angles(s.matrix) + d_angles
        out[s.id] = biwi_matrix_to_rotation(angles_to_biwi_matrix(a))
    return out


def test_a_known_angle_offset_gives_its_mae(tmp_path):
    gt = {
        f"{seq:02d}/frame_{i:05d}": a
        for i, (seq, a) in enumerate(zip([1, 1, 2, 2, 2], _angles(5, 2), strict=True))
    }
    write_biwi_native(tmp_path, gt)
    ds = read_biwi(tmp_path)
    d = np.array([2.0, -3.0, 4.0])  # pitch, yaw, roll
    biwi_predictions(tmp_path / "p.json", _offset_predictions(ds.samples, d))
    res = score_biwi(ds, read_biwi_predictions(tmp_path / "p.json"))
    row = res.tables["overall (mean absolute error, degrees; matrix errors)"]["all"]
    assert (row["pitch"], row["yaw"], row["roll"]) == pytest.approx((2.0, 3.0, 4.0), abs=1e-4)
    assert row["MAE"] == pytest.approx(3.0, abs=1e-4)
    assert set(res.tables["per sequence"]) == {"01", "02"} and res.counts["scored"] == 5


def test_a_known_rotation_gives_the_papers_matrix_errors(tmp_path):
    a = _angles(6, 3, 40.0)
    write_biwi_npz(tmp_path / "b.npz", a)
    ds = read_biwi(tmp_path / "b.npz")
    assert ds.kind == "npz" and len(ds.samples) == 6
    np.testing.assert_allclose([biwi_matrix_to_angles(s.matrix) for s in ds.samples], a, atol=1e-9)
    theta = 7.0
    turn = rotation(0, 0, theta)  # about the optical axis: R_pred R_gt^T is this turn
    preds = {s.id: turn @ biwi_matrix_to_rotation(s.matrix) for s in ds.samples}
    preds["npz/00005"] = "no face found"
    biwi_predictions(tmp_path / "p.json", preds)
    res = score_biwi(ds, read_biwi_predictions(tmp_path / "p.json"))
    row = res.tables["overall (mean absolute error, degrees; matrix errors)"]["all"]
    assert row["angle_deg"] == pytest.approx(theta, abs=1e-6)
    assert row["frobenius"] == pytest.approx(
        2 * np.sqrt(2) * np.sin(np.radians(theta) / 2), abs=1e-9
    )
    assert res.missing == ["npz/00005"] and res.counts["scored"] == 5
    assert ds.npz_images().shape == (6, 64, 64, 3)


def test_protocol1_leaves_out_poses_beyond_99_degrees(tmp_path):
    gt = {
        "01/frame_00001": np.array([0.0, 10.0, 0.0]),
        "01/frame_00002": np.array([100.0, 0.0, 0.0]),
    }
    write_biwi_native(tmp_path, gt)
    ds = read_biwi(tmp_path)
    preds = _offset_predictions(ds.samples, np.zeros(3))
    res = score_biwi(ds, preds)
    assert res.counts["scored"] == 1 and res.excluded[0]["id"] == "01/frame_00002"
    assert score_biwi(ds, preds, "raw").counts["scored"] == 2


def test_prediction_file_refusals(tmp_path):
    bad = {
        "predictions": {"01/frame_00001": {"rotation_matrix": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}}
    }
    (tmp_path / "p.json").write_text(json.dumps(bad))
    with pytest.raises(
        InputError,
        match=r"p\.json: prediction '01/frame_00001': rotation_matrix is not a 3x3 rotation",
    ):
        read_biwi_predictions(tmp_path / "p.json")
    (tmp_path / "q.json").write_text("[]")
    with pytest.raises(
        InputError, match=r"q\.json: expected an object with a 'predictions' object"
    ):
        read_biwi_predictions(tmp_path / "q.json")


def test_a_frames_file_scores_only_its_frames(tmp_path):
    gt = {
        f"{seq:02d}/frame_{i:05d}": a
        for i, (seq, a) in enumerate(zip([1, 1, 2, 2, 12], _angles(5, 4), strict=True))
    }
    write_biwi_native(tmp_path, gt)
    ds = read_biwi(tmp_path)
    offsets = {s.id: np.array([1.0, 0.0, 0.0]) * (k + 1) for k, s in enumerate(ds.samples)}
    # score_biwi takes BIWI matrices (what read_biwi_predictions gives)
    preds = {s.id: angles_to_biwi_matrix(gt[s.id] + offsets[s.id]) for s in ds.samples}
    frames = tmp_path / "subset.txt"
    frames.write_text(
        "# the published subset\n"
        "02/frame_00003\n"
        "\n"
        "kinect_head_pose_db\\hpdb\\1\\frame_0_rgb.png\n"  # numbers compare as numbers
        "/data/hpdb/12/frame_00004_pose.txt\n"
    )
    res = score_biwi(ds, preds, frames=frames)
    assert [r["id"] for r in res.per_sample] == [
        "01/frame_00000",
        "02/frame_00003",
        "12/frame_00004",
    ]
    row = res.tables["overall (mean absolute error, degrees; matrix errors)"]["all"]
    assert row["pitch"] == pytest.approx((1 + 4 + 5) / 3, abs=1e-4)  # only those frames
    assert res.counts["frames"] == 3 and res.counts["unknown ids"] == 0
    assert res.settings["frames"] == f"{frames} (3 frames)"
    assert score_biwi(ds, preds).settings["frames"] == "all"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("01/frame_00000\n02/frame_00009\n", r"subset\.txt:2: '02/frame_00009' is not a frame"),
        ("01/frame_00000\n\n1/frame_0\n", r"subset\.txt:3: frame 01/frame_00000 is listed twice"),
        ("01/frame_00000\nframe_00001\n", r"subset\.txt:2: expected a BIWI frame"),
        ("03/frame_00001\n", r"subset\.txt:1: '03/frame_00001' is not a frame of the BIWI copy"),
        ("# nothing\n\n", r"subset\.txt: lists no frames"),
    ],
)
def test_a_bad_frames_file_names_the_file_and_line(tmp_path, text, message):
    write_biwi_native(tmp_path, {"01/frame_00000": np.zeros(3), "02/frame_00001": np.ones(3)})
    ds = read_biwi(tmp_path)
    (tmp_path / "subset.txt").write_text(text)
    with pytest.raises(InputError, match=message):
        score_biwi(ds, {}, frames=tmp_path / "subset.txt")


def test_a_frames_file_of_npz_indices(tmp_path):
    write_biwi_npz(tmp_path / "b.npz", _angles(4, 5, 40.0))
    ds = read_biwi(tmp_path / "b.npz")
    (tmp_path / "f.txt").write_text("npz/00002\n0\n")
    preds = {s.id: s.matrix for s in ds.samples}
    res = score_biwi(ds, preds, frames=tmp_path / "f.txt")
    assert [r["id"] for r in res.per_sample] == ["npz/00000", "npz/00002"]
    (tmp_path / "f.txt").write_text("npz/00009\n")
    with pytest.raises(InputError, match=r"f\.txt:1: 'npz/00009' is not a frame"):
        score_biwi(ds, preds, frames=tmp_path / "f.txt")
