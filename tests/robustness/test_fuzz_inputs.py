"""Each verb's file inputs, truncated, bit-flipped, emptied and of the wrong type (seeded):
exit 1 with the file named, never a traceback (exit 70) (issue 36)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dad3dheads.cli.main import main

KINDS = ("truncated", "flipped", "empty", "wrong_type")


def _damage(data: bytes, kind: str, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    if kind == "truncated":
        return data[: max(1, int(len(data) * rng.uniform(0.1, 0.9)))]
    if kind == "flipped":
        out = bytearray(data)
        for i in rng.choice(len(out), size=min(len(out), max(1, len(out) // 20)), replace=False):
            out[i] ^= int(rng.integers(1, 256))
        return bytes(out)
    if kind == "empty":
        return b""
    return b"\x89PNG\r\n\x1a\n" + bytes(rng.integers(0, 256, 64, dtype=np.uint8))  # not JSON


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from PIL import Image

    from tests.benchmark.test_benchmark import make_gt

    d = tmp_path_factory.mktemp("fuzz")
    Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(d / "face.png")
    (d / "pins.json").write_text(json.dumps([{"vertex": 1, "x": 30, "y": 30}] * 8))
    (d / "lm.json").write_text(json.dumps([[10.0 + i % 9, 10.0 + i // 9] for i in range(68)]))
    pts = [[10.0 + i % 9, 10.0 + i // 9] for i in range(68)]
    (d / "gt2d.json").write_text(json.dumps([{"image": "face.png", "landmarks_68": pts}]))
    from dad3dheads.benchmark import save_ground_truth_npz

    gt = make_gt(2)
    save_ground_truth_npz(gt, d / "gt.npz")
    (d / "gt.json").write_text(json.dumps({g.id: {"vertices": g.vertices.tolist()} for g in gt}))
    (d / "config.yaml").write_text("data:\n  batch_size: 4\ntrainer:\n  max_epochs: 1\n")
    from dad3dheads.inference.default_model import model_checkpoint

    (d / "model.pt").write_bytes(model_checkpoint("synthetic").read_bytes())
    (d / "params.json").write_text(json.dumps({"shape": [0.5, -0.2], "jaw_pose": [0.1, 0, 0]}))
    from dad3dheads.headmodel import load_head_model
    from dad3dheads.headmodel.formats import save_npz

    save_npz(load_head_model("open"), d / "head.npz", float_dtype=np.float32)
    pts21 = [[30.0 + i, 20.0 + i] for i in range(21)]
    rec = {"image": "face.png", "split": "train", "points_21": pts21, "yaw_deg": 10.0,
           "yaw_over_90": False, "source_index": 0}  # fmt: skip
    (d / "aflw.json").write_text(json.dumps(rec) + "\n")
    assert main(["export", "onnx", "--out", str(d / "model.onnx"), "--batch", "1"]) == 0
    return d


def _cases(d):
    out, js, ply, face = str(d / "out"), str(d / "out.json"), str(d / "out.ply"), d / "face.png"
    return [
        ("pins.json", lambda p: ["fit", str(d / "face.png"), "--pins", str(p), "--out", out]),
        ("lm.json", lambda p: ["fit", str(d / "face.png"), "--landmarks", str(p), "--out", out]),
        ("gt2d.json", lambda p: ["dataset", "import-landmarks", "--gt", str(p), "--out", js]),
        ("gt2d.json", lambda p: ["benchmark", "landmarks", "--gt", str(p), "--out", out]),
        ("gt.npz", lambda p: ["benchmark", "convert", str(p), out + ".npz", "--kind", "gt"]),
        ("face.png", lambda p: ["fit", str(p), "--pins", str(d / "pins.json"), "--out", out]),
        ("face.png", lambda p: ["predict", str(p), "--out", out, "--no-progress"]),
        ("model.pt", lambda p: ["predict", str(face), "--checkpoint", str(p), "--out", out]),
        ("config.yaml", lambda p: ["train", "--config", str(p), f"data.root={d}"]),
        ("gt.npz", lambda p: ["benchmark", "score", "--gt", str(p), "--submission", str(p),
                              "--head-model", "open"]),
        ("gt.json", lambda p: ["benchmark", "convert", str(p), out + ".npz", "--kind", "gt"]),
        ("params.json", lambda p: ["headmodel", "export", "--model", "open", "--params", str(p),
                                   "--out", out + ".obj"]),
        ("head.npz", lambda p: ["headmodel", "export", "--model", f"npz:{p}", "--out", ply]),
        ("head.npz", lambda p: ["fit", str(face), "--pins", str(d / "pins.json"), "--head-model",
                                f"npz:{p}", "--out", out]),
        ("aflw.json", lambda p: ["dataset", "import-landmarks", "--protocol", "aflw21", "--gt",
                                 str(p), "--out", js, "--no-progress"]),
        ("model.onnx", lambda p: ["predict", str(face), "--onnx", str(p), "--out", out,
                                  "--no-progress"]),
        ("face.png", lambda p: ["annotate", "init", str(p.parent / f"proj_{p.stem}"),
                                "--images", str(p), "--no-suggest"]),
    ]  # fmt: skip


@pytest.mark.parametrize("kind", KINDS)
def test_damaged_inputs_are_named_errors(files, kind, tmp_path, capsys):
    for name, argv in _cases(files):
        for seed in range(2):
            src = files / name
            bad = tmp_path / f"{seed}_{name}"
            bad.write_bytes(_damage(src.read_bytes(), kind, seed))
            if name in ("gt2d.json", "aflw.json"):  # images relative to the file
                (tmp_path / "face.png").write_bytes((files / "face.png").read_bytes())
            code = main(argv(bad))
            err = capsys.readouterr().err
            assert code != 70 and "Traceback" not in err, (name, kind, seed, err)
            if code != 0:  # some damage leaves a valid file: then another input may be named
                named = bad.name in err or (name == "config.yaml" and "not a DAD-3DHeads" in err)
                assert code in (1, 2) and named, (name, kind, seed, code, err)
