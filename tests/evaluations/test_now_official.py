"""``dad3d predict --for now`` on the official layout's root (``NoW_Dataset/``, with
``final_release_version/`` inside and the image lists beside it), and predictions whose
7-point ``.npy`` files are ``(1, 7, 3)``, as NoW submissions save them (issue 39)."""

import json

import numpy as np

from dad3dheads.cli.main import main
from tests.evaluations.fabricate import write_now


def test_predict_for_now_takes_the_official_root_and_scores_1x7x3_landmarks(
    tmp_path, head, tiny_checkpoint, capsys
):
    base, lines = write_now(tmp_path / "dl", head)
    root = base.parent  # NoW_Dataset/
    assert root.name == "NoW_Dataset"
    (base / "imagepathsvalidation.txt").rename(root / "imagepathsvalidation.txt")
    pred = tmp_path / "pred"
    argv = ["predict", "--for", "now", str(root), "--out", str(pred), "--json", "--no-progress"]
    assert main([*argv, "--checkpoint", str(tiny_checkpoint), "--no-flip", "--shift", "0"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["predicted"] == len(lines) == 4 and summary["failed"] == 0
    for line in lines:  # PRED/<subject>/<challenge>/<image>.obj and .npy, per listed image
        stem = pred / line.rsplit(".", 1)[0]
        assert stem.with_suffix(".obj").is_file()
        lm = np.load(stem.with_suffix(".npy"))
        assert lm.shape == (7, 3)
        np.save(stem.with_suffix(".npy"), lm[None])  # as the official 7-point files
    score = ["benchmark", "now", "--dataset", str(root), "--predictions", str(pred)]
    assert main([*score, "--workers", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["counts"]["scored"] == 4, result["counts"]


def test_predict_for_benchmark_is_a_library_call(tmp_path, head, tiny_checkpoint):
    from dad3dheads.inference import Predictor
    from dad3dheads.inference.evaluation import EVALUATION_SETTINGS, predict_for_benchmark

    base, _ = write_now(tmp_path / "dl", head)
    predictor = Predictor.load(tiny_checkpoint, flip=False, shift=0, **EVALUATION_SETTINGS)
    run = predict_for_benchmark(predictor, "now", base.parent, tmp_path / "pred")
    assert (run.total, run.predicted, run.failed) == (4, 4, {})
    assert len(list((tmp_path / "pred").rglob("*.obj"))) == 4
