"""``dad3d benchmark pose|now|stirling`` and ``dad3d predict --for now|stirling|biwi`` on
fabricated copies of the datasets: two commands from images to a score."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dad3dheads.cli import evaluations_cmd
from dad3dheads.cli.main import main
from dad3dheads.evaluations.biwi import angles_to_biwi_matrix, biwi_matrix_to_rotation
from tests.evaluations.fabricate import (
    biwi_predictions,
    write_biwi_native,
    write_biwi_npz,
    write_now,
    write_prediction,
    write_stirling,
)


def test_the_parsers_constants_are_the_librarys():
    from dad3dheads.evaluations.biwi_score import BIWI_PROTOCOLS
    from dad3dheads.evaluations.now import NOW_CHALLENGES
    from dad3dheads.evaluations.shape import REFINE_MODES

    assert evaluations_cmd.BIWI_PROTOCOLS == BIWI_PROTOCOLS
    assert evaluations_cmd.REFINE_MODES == REFINE_MODES
    assert tuple(NOW_CHALLENGES) == evaluations_cmd.NOW_CHALLENGES


def test_benchmark_pose(tmp_path, capsys):
    gt = {
        "03/frame_00001": np.array([5.0, 10.0, -3.0]),
        "03/frame_00002": np.array([-8.0, 40.0, 2.0]),
    }
    write_biwi_native(tmp_path / "biwi", gt)
    preds = {
        k: biwi_matrix_to_rotation(angles_to_biwi_matrix(a + np.array([1.0, 0, 0])))
        for k, a in gt.items()
    }
    biwi_predictions(tmp_path / "biwi_predictions.json", preds)
    out = tmp_path / "out"
    argv = ["benchmark", "pose", "--dataset", "biwi", str(tmp_path / "biwi")]
    assert main([*argv, "--predictions", str(tmp_path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "scored 2" in text and "pitch 1.0000" in text
    res = json.loads((out / "results.json").read_text())
    assert res["tables"]["per sequence"]["03"]["frames"] == 2
    assert (out / "per_sample.csv").read_text().count("03/frame_") == 2
    assert main([*argv, "--predictions", str(tmp_path / "nope.json")]) == 1
    assert "nope.json: cannot read the predictions" in capsys.readouterr().err
    (tmp_path / "subset.txt").write_text("03/frame_00002\n")
    code = main([*argv, "--predictions", str(tmp_path), "--frames", str(tmp_path / "subset.txt")])
    assert code == 0 and "frames 1, scored 1" in capsys.readouterr().out
    (tmp_path / "subset.txt").write_text("03/frame_00002\n03/frame_00007\n")
    code = main([*argv, "--predictions", str(tmp_path), "--frames", str(tmp_path / "subset.txt")])
    assert code == 1 and "subset.txt:2: '03/frame_00007' is not a frame" in capsys.readouterr().err


def test_benchmark_now_and_stirling(tmp_path, head, capsys):
    _, lines = write_now(tmp_path / "now", head)
    for line in lines:
        subj, ch, name = line.split("/")
        write_prediction(tmp_path / "pn" / subj / ch, name[:-4], head, landmarks=ch != "selfie")
    argv = ["benchmark", "now", "--dataset", str(tmp_path / "now"), "--predictions"]
    code = main([*argv, str(tmp_path / "pn"), "--head-model", "open", "--workers", "1", "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["counts"]["scored"] == 4
    assert res["tables"]["per condition"]["selfie"]["median_mm"] < 1e-6
    ids = write_stirling(tmp_path / "st", head)
    for i in ids:
        q, stem = i.split("/")
        write_prediction(tmp_path / "ps" / q, stem, head)
    argv = ["benchmark", "stirling", "--dataset", str(tmp_path / "st"), "--predictions"]
    assert main([*argv, str(tmp_path / "ps"), "--workers", "2", "--out", str(tmp_path / "o")]) == 0
    assert "HQ frontal" in (tmp_path / "o" / "tables.md").read_text()


class _OneFace:
    """A stand-in for RetinaFace: one face in the middle of every image."""

    def __init__(self, *args, **kwargs):
        pass

    def __call__(self, image):
        from dad3dheads.inference import Detection

        h, w = image.shape[:2]
        return [Detection(bbox=(w * 0.3, h * 0.25, w * 0.4, h * 0.5), score=0.99)]


@pytest.fixture
def one_face(monkeypatch):
    import dad3dheads.inference

    monkeypatch.setattr(dad3dheads.inference, "RetinaFaceDetector", _OneFace)


def test_predict_for_each_benchmark_then_score(tmp_path, head, tiny_checkpoint, one_face, capsys):
    common = ["--checkpoint", str(tiny_checkpoint), "--no-progress", "--shift", "0", "--no-flip"]
    # BIWI, pre-cropped: the crops' own face boxes
    write_biwi_npz(tmp_path / "b.npz", np.array([[0.0, 10.0, 0.0], [5.0, -20.0, 3.0]]))
    assert (
        main(
            [
                "predict",
                "--for",
                "biwi",
                str(tmp_path / "b.npz"),
                "--out",
                str(tmp_path / "pb"),
                *common,
            ]
        )
        == 0
    )
    data = json.loads((tmp_path / "pb" / "biwi_predictions.json").read_text())
    assert set(data["predictions"]) == {"npz/00000", "npz/00001"}
    assert (
        main(
            [
                "benchmark",
                "pose",
                "--dataset",
                "biwi",
                str(tmp_path / "b.npz"),
                "--predictions",
                str(tmp_path / "pb"),
            ]
        )
        == 0
    )
    # BIWI, native frames: the detector, and the rgb.cal focal length
    write_biwi_native(tmp_path / "bn", {"01/frame_00004": np.zeros(3)})
    assert (
        main(
            [
                "predict",
                "--for",
                "biwi",
                str(tmp_path / "bn"),
                "--out",
                str(tmp_path / "pbn"),
                *common,
            ]
        )
        == 0
    )
    assert (
        "01/frame_00004"
        in json.loads((tmp_path / "pbn" / "biwi_predictions.json").read_text())["predictions"]
    )
    # NoW: the dataset's face boxes; the neutral mesh and its 7 landmarks
    write_now(tmp_path / "now", head)
    assert (
        main(
            [
                "predict",
                "--for",
                "now",
                str(tmp_path / "now"),
                "--out",
                str(tmp_path / "pn"),
                *common,
            ]
        )
        == 0
    )
    meshes = sorted((tmp_path / "pn").rglob("*.obj"))
    assert len(meshes) == 4 and meshes[0].with_suffix(".npy").is_file()
    assert np.load(meshes[0].with_suffix(".npy")).shape == (7, 3)
    capsys.readouterr()
    assert (
        main(
            [
                "benchmark",
                "now",
                "--dataset",
                str(tmp_path / "now"),
                "--predictions",
                str(tmp_path / "pn"),
                "--workers",
                "1",
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["counts"]["scored"] == 4
    # Stirling: the detector's face
    write_stirling(tmp_path / "st", head)
    assert (
        main(
            [
                "predict",
                "--for",
                "stirling",
                str(tmp_path / "st"),
                "--out",
                str(tmp_path / "ps"),
                *common,
            ]
        )
        == 0
    )
    assert len(list((tmp_path / "ps").rglob("*.obj"))) == 3
    # one input only
    assert (
        main(
            [
                "predict",
                "--for",
                "now",
                str(tmp_path),
                str(tmp_path),
                "--out",
                str(tmp_path / "x"),
                *common,
            ]
        )
        == 1
    )
    assert "--for now takes one input" in capsys.readouterr().err


def test_benchmark_now_with_nothing_scorable_says_why_and_fails(tmp_path, head, capsys):
    """Issue 36, M20: a broken NoW .pp failed every sample with exit 0, the reason only in
    per_sample.csv."""
    _, lines = write_now(tmp_path / "now", head)
    for line in lines:
        subj, ch, name = line.split("/")
        write_prediction(tmp_path / "pn" / subj / ch, name[:-4], head)
    for pp in (tmp_path / "now").rglob("*.pp"):
        pp.write_text("<not a picked-points file")
    argv = ["benchmark", "now", "--dataset", str(tmp_path / "now"), "--predictions"]
    assert main([*argv, str(tmp_path / "pn"), "--workers", "1"]) == 1
    err = capsys.readouterr().err
    assert "not scored:" in err and ".pp" in err and "no sample could be scored" in err
