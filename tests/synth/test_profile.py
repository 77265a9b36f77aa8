"""Face profiling (300W-LP's recipe): photos turned to new poses with exact labels."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dad3dheads.cli.main import main
from dad3dheads.data.check import check_dataset_report
from dad3dheads.data.format import read_annotation, read_split
from dad3dheads.synth.profile import ProfileConfig, Profiler, fill_holes


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    """A rendered head (the synthetic engine's) and its projected 68 landmarks, as a
    landmark JSON beside the image."""
    from dad3dheads.data.torch_dataset import DAD3DHeadsDataset, crop_transform_from_tensor
    from dad3dheads.headmodel import assets_from_model, load_head_model
    from dad3dheads.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("prof") / "src"
    synthesize(root, {"val": 1}, SynthConfig(width=160, height=160, seed=4), progress=False)
    assets = assets_from_model(load_head_model("open"))
    ds = DAD3DHeadsDataset(root, "val", assets, image_size=64, normalize=False)
    s = ds[0]
    pts = crop_transform_from_tensor(s["crop"]).invert(s["landmarks_crop"].double()).numpy()
    folder = ds.dataset_dir
    entry = {"image": ds.records[0].img_path, "landmarks_68": pts.tolist()}
    path = tmp_path_factory.mktemp("lm") / "faces.json"
    path.write_text(json.dumps([entry]))
    return folder, path


def test_fill_holes_spreads_the_surroundings():
    img = np.zeros((20, 30, 3))
    img[:, :15] = 1.0
    hole = np.zeros((20, 30), bool)
    hole[5:15, 10:20] = True
    out = fill_holes(img, hole)
    assert np.all(out[~hole] == img[~hole])
    assert out[10, 10, 0] > 0.5 > out[10, 19, 0]  # each side fills from its neighbours
    with pytest.raises(ValueError, match="nothing to fill"):
        fill_holes(img, np.ones((20, 30), bool))


def test_profiled_photos_are_a_valid_dataset_with_the_turns_asked_for(photo, tmp_path):
    folder, landmarks = photo
    out = tmp_path / "out"
    code = main(
        [
            "synth", "--from-photos", str(folder), "--landmarks", str(landmarks),
            "--out", str(out), "--yaw-steps", "30,60", "--pitch-steps", "20", "--no-progress",
        ]
    )  # fmt: skip
    assert code == 0
    report = check_dataset_report(out, ["train"], None)
    assert report.problems == [] and report.samples == {"train": 4}
    records = read_split(out / "DAD-3DHeadsDataset", "train")
    assert [r.item_id for r in records] == ["p00000_0", "p00000_1", "p00000_2", "p00000_3"]
    profiler = Profiler("open", ProfileConfig())
    poses = []
    for r in records:
        ann = read_annotation(out / "DAD-3DHeadsDataset" / r.annotation_path)
        R = ann.model_view[:3, :3]
        poses.append(profiler.face_pose_deg(np.diag([1.0, -1.0, -1.0]) @ R))
    yaws = np.array([p[0] for p in poses])
    # the turns are exact in the labels: yaw away from the face's own side by 30 and 60
    side = 1.0 if yaws[0] >= 0 else -1.0
    np.testing.assert_allclose(side * (yaws[1:3] - yaws[0]), [30.0, 60.0], atol=3.0)
    assert poses[3][1] - poses[0][1] == pytest.approx(20.0, abs=3.0)
    assert records[2].attributes["pose"] in ("sided", "atypical")
    # the split is never written over
    assert main(["synth", "--from-photos", str(folder), "--landmarks", str(landmarks),
                 "--out", str(out), "--no-progress"]) == 1  # fmt: skip


def test_from_photos_needs_its_landmarks(photo, tmp_path, capsys):
    folder, _ = photo
    assert main(["synth", "--from-photos", str(folder), "--out", str(tmp_path / "o")]) == 1
    assert "--landmarks" in capsys.readouterr().err
