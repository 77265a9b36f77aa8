"""The verbs that read a whole tree of files (``dataset check``, ``benchmark pose|now|stirling``,
``predict`` on a video): each file of the tree in turn truncated, bit-flipped, emptied or
replaced by another type (seeded). Never a traceback (exit 70); a run that fails, or that
reports a sample it could not use, names the damaged file (issue 36)."""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from dad3dheads.cli.main import main
from tests.robustness.test_fuzz_inputs import KINDS, _damage


@pytest.fixture(scope="module")
def trees(tmp_path_factory):
    """One small copy of each tree, untouched (each case damages its own copy)."""
    from dad3dheads.headmodel import load_head_model
    from tests.data.test_format_check import make_dataset
    from tests.evaluations.fabricate import (
        biwi_predictions,
        write_biwi_native,
        write_now,
        write_prediction,
        write_stirling,
    )

    d = tmp_path_factory.mktemp("trees")
    make_dataset(d / "ds", load_head_model("open"), n=2)

    gt = {"03/frame_00001": np.array([5.0, 10.0, -3.0]), "03/frame_00002": np.array([-8, 40, 2.0])}
    write_biwi_native(d / "biwi", gt)
    biwi_predictions(d / "biwi" / "biwi_predictions.json", {k: np.eye(3) for k in gt})

    head = _head()
    _, lines = write_now(d / "now", head)
    for line in lines:
        subj, ch, name = line.split("/")
        write_prediction(d / "now" / "pred" / subj / ch, name[:-4], head)
    for i in write_stirling(d / "st", head):
        q, stem = i.split("/")
        write_prediction(d / "st" / "pred" / q, stem, head)
    (d / "st" / "views.txt").write_text("f1001_01_frontal frontal\nF1001_07_side side\n")

    from dad3dheads.video import VideoWriter
    from tests.video.test_io import frames

    with VideoWriter(d / "clip.mp4", 25.0, (64, 48)) as w:
        for f in frames(8, 64, 48):
            w.write(f)
    return d


def _head():
    import dad3dheads.openhead  # noqa: F401
    from dad3dheads.evaluations import landmarks_from_embedding
    from dad3dheads.headmodel import assets_from_model, load_head_model
    from tests.evaluations.fabricate import Head

    data = load_head_model("open")
    emb = assets_from_model(data).landmarks_68
    v, f = np.asarray(data.v_template, np.float64), np.asarray(data.faces, np.int64)
    lm = landmarks_from_embedding(v, f, emb.face_index, emb.barycentric)
    return Head(v, f, lm, np.asarray(emb.face_index), np.asarray(emb.barycentric))


DS_FILES = ["**/train.json", "**/annotations/s0.json", "**/images/s1.png"]
# (tree, the files to damage (globs), argv for the tree's copy)
CASES = {
    "dataset check": (
        "ds",
        DS_FILES,
        lambda t, o: ["dataset", "check", str(t), "--head-model", "open"],
    ),
    "dataset stats": ("ds", DS_FILES, lambda t, o: ["dataset", "stats", str(t), "--out", str(o)]),
    "dataset sheet": (
        "ds",
        DS_FILES,
        lambda t, o: ["dataset", "sheet", str(t), "--out", str(o) + ".png", "--head-model", "open"],
    ),
    "benchmark make-gt": (
        "ds",
        DS_FILES,
        lambda t, o: ["benchmark", "make-gt", "--dataset", str(t), "--split", "train",
                      "--out", str(o) + ".npz"],
    ),
    "predict-dataset": (
        "ds",
        DS_FILES,
        lambda t, o: ["predict-dataset", "--dataset", str(t), "--split", "train", "--out",
                      str(o) + ".json", "--no-flip", "--zoom", "1", "--no-progress"],
    ),
    "benchmark pose": (
        "biwi",
        ["**/frame_00001_pose.txt", "**/rgb.cal", "biwi_predictions.json"],
        lambda t, o: ["benchmark", "pose", "--dataset", "biwi", str(t),
                      "--predictions", str(t / "biwi_predictions.json"), "--out", str(o)],
    ),
    "benchmark now": (
        "now",
        ["**/scans/**/*.obj", "**/*.pp", "**/imagepathsvalidation.txt",
         "**/detected_face/*/selfie/*.npy", "pred/*/selfie/*.obj", "pred/*/selfie/*.npy"],
        lambda t, o: ["benchmark", "now", "--dataset", str(t), "--predictions", str(t / "pred"),
                      "--workers", "1", "--out", str(o)],
    ),
    "benchmark stirling": (
        "st",
        ["F_3D_N/*.obj", "**/*.lnd", "views.txt", "pred/HQ/*.obj", "pred/LQ/*_side.npy"],
        lambda t, o: ["benchmark", "stirling", "--dataset", str(t), "--predictions",
                      str(t / "pred"), "--views", str(t / "views.txt"), "--workers", "1",
                      "--out", str(o)],
    ),
}  # fmt: skip


def _one(tree: Path, pattern: str) -> Path:
    hits = sorted(tree.glob(pattern))
    assert hits, (tree, pattern)  # the fixture holds what the case damages
    return hits[0]


@pytest.mark.parametrize("verb", list(CASES))
@pytest.mark.parametrize("kind", KINDS)
def test_a_damaged_file_in_a_tree_is_named(trees, verb, kind, tmp_path, capsys):
    name, patterns, argv = CASES[verb]
    for k, pattern in enumerate(patterns):
        for seed in range(2):
            tree = tmp_path / f"{k}_{seed}"
            shutil.copytree(trees / name, tree)
            bad = _one(tree, pattern)
            bad.write_bytes(_damage(bad.read_bytes(), kind, seed))
            code = main(argv(tree, tmp_path / f"out_{k}_{seed}"))
            out, err = capsys.readouterr()
            text = out + err
            assert code != 70 and "Traceback" not in text, (verb, pattern, kind, seed, text)
            plt = sys.modules.get("matplotlib.pyplot")
            assert plt is None or not plt.get_fignums(), (verb, "a figure left open on an error")
            reported = code != 0 or re.search(r"(not scored|failed):? [1-9]", text)
            if reported:  # some damage leaves a valid file: nothing is then reported
                assert code in (0, 1, 2) and bad.name in text, (verb, pattern, kind, seed, text)


@pytest.mark.parametrize("kind", KINDS)
def test_a_damaged_video_is_named_and_the_next_input_goes_on(trees, kind, tmp_path, capsys):
    """``predict`` on a damaged video then a good image: the video named, the image done."""
    from PIL import Image

    for seed in range(2):
        bad = tmp_path / f"clip_{seed}.mp4"
        bad.write_bytes(_damage((trees / "clip.mp4").read_bytes(), kind, seed))
        good = tmp_path / "face.png"
        Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(good)
        out = tmp_path / f"out_{seed}"
        code = main(["predict", str(bad), str(good), "--out", str(out), "--no-progress"])
        text = "".join(capsys.readouterr())
        assert code != 70 and "Traceback" not in text, (kind, seed, text)
        if code != 0:
            assert code == 1 and str(bad) in text, (kind, seed, text)
        assert (out / "face.json").exists() or "face.png" in text, text
