"""Inference on images: crop / uncrop exactness, outputs, no-face and unreadable inputs."""

import json

import numpy as np
import pytest
import torch

from dad3dheads.cli.main import main
from dad3dheads.data.torch_dataset import DAD3DHeadsDataset, crop_transform_from_tensor
from dad3dheads.inference import Predictor, face_to_head_box


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    from dad3dheads.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("inf") / "d"
    synthesize(root, {"test": 3}, SynthConfig(width=128, height=112, antialias=1), progress=False)
    return root


def test_face_to_head_box_scales_about_a_shifted_centre():
    x, y, w, h = face_to_head_box((10, 20, 100, 120), scale=(2.0, 1.5), shift=(0.1, -0.2))
    assert (w, h) == (200.0, 180.0)
    assert x + w / 2 == pytest.approx(10 + 50 + 10) and y + h / 2 == pytest.approx(20 + 60 - 24)


def test_predictor_crop_is_the_datasets_and_points_map_back_exactly(tiny_checkpoint, synth_root):
    from PIL import Image

    predictor = Predictor.load(tiny_checkpoint, flip=False, shift=0)  # one pass, as the net
    ds = DAD3DHeadsDataset(synth_root, "test", predictor.model.assets, image_size=64)
    rec = ds.records[1]
    image = np.asarray(Image.open(ds.dataset_dir / rec.img_path).convert("RGB"))
    res = predictor.predict(image, boxes=[rec.bbox], box_kind="head")
    (head,) = res.heads
    assert res.size == (128, 112) and head.score == 1.0
    ref = crop_transform_from_tensor(ds[1]["crop"])
    assert head.crop.origin == ref.origin and head.crop.scale == pytest.approx(ref.scale)
    assert head.crop.pad == ref.pad
    # the network's crop pixels, mapped to the image and back, within 0.5 px (float32 net)
    back = head.crop.apply(torch.from_numpy(head.vertices))[:, :2].numpy()
    m = predictor.model
    with torch.no_grad():
        x = ds[1]["image"][None]
        from dad3dheads.model import decode

        _, crop_pts, _ = decode(m.net(x).params, m.spec, m.layer, 64)
    assert np.abs(back - crop_pts[0, :, :2].double().numpy()).max() < 0.5
    # the same crop gives the same network input as the dataset's
    assert head.landmarks_68.shape == (68, 2) and head.landmarks_191.shape[1] == 2
    assert head.landmarks_445 is None  # the open head model has no 445 set
    np.testing.assert_allclose(head.rotation_matrix @ head.rotation_matrix.T, np.eye(3), atol=1e-5)
    out = res.to_json()
    assert set(out) == {"image", "size", "heads"} and "landmarks_445" not in out["heads"][0]
    assert set(out["heads"][0]["euler_deg"]) == {"yaw", "pitch", "roll"}


@pytest.fixture(scope="module")
def good_image(synth_root):
    return sorted((synth_root / "DAD-3DHeadsDataset" / "test" / "images").iterdir())[0]


@pytest.fixture(scope="module")
def predicted_folder(tiny_checkpoint, good_image, tmp_path_factory):
    """``predict`` on a good photo and a folder holding a blank and a broken image
    (shared by the tests below): the return code, stderr, and the paths."""
    import contextlib
    import io
    from types import SimpleNamespace

    from PIL import Image

    tmp = tmp_path_factory.mktemp("predict_cli")
    blank = tmp / "in" / "blank.png"
    blank.parent.mkdir()
    Image.fromarray(np.full((120, 160, 3), 128, np.uint8)).save(blank)
    broken = tmp / "in" / "broken.jpg"
    broken.write_bytes(b"not an image")
    out = tmp / "out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(
            ["predict", str(good_image), str(blank.parent), "--out", str(out), "--checkpoint",
             str(tiny_checkpoint), "--no-progress"]
        )  # fmt: skip
    return SimpleNamespace(rc=rc, err=err.getvalue(), out=out, blank=blank, broken=broken)


@pytest.fixture(scope="module")
def predicted_with_bbox(tiny_checkpoint, good_image, tmp_path_factory):
    """``predict --bbox`` on the good photo: (return code, output folder)."""
    out = tmp_path_factory.mktemp("predict_bbox") / "o2"
    rc = main(
        ["predict", str(good_image), "--out", str(out), "--checkpoint",
         str(tiny_checkpoint), "--bbox", "30,20,60,70", "--no-progress"]
    )  # fmt: skip
    return rc, out


def test_predict_cli_reports_each_bad_input_and_goes_on(predicted_folder):
    run = predicted_folder
    assert run.rc == 1  # one input failed; the others were still processed
    assert f"{run.broken}: cannot read as an image" in run.err
    assert f"{run.blank}: no face found" in run.err


def test_predict_cli_writes_an_empty_result_and_an_overlay_without_a_face(predicted_folder):
    out = predicted_folder.out
    blank_json = json.loads((out / "blank.json").read_text())
    assert blank_json["heads"] == [] and blank_json["size"] == [160, 120]
    assert (out / "blank_overlay.png").is_file()


def test_predict_cli_writes_one_mesh_per_detected_head(predicted_folder, good_image):
    out, stem = predicted_folder.out, good_image.stem
    res = json.loads((out / f"{stem}.json").read_text())
    assert res["image"] == str(good_image)
    assert len(res["heads"]) == len(list(out.glob(f"{stem}_*.obj")))


def test_predict_cli_bbox_skips_detection(predicted_with_bbox, good_image):
    """--bbox skips detection: exactly that head."""
    rc, out = predicted_with_bbox
    assert rc == 0
    res = json.loads((out / f"{good_image.stem}.json").read_text())
    assert len(res["heads"]) == 1 and res["heads"][0]["bbox"] == [30.0, 20.0, 60.0, 70.0]


def test_predict_cli_writes_the_mesh_and_an_overlay_of_the_image_size(
    predicted_with_bbox, good_image
):
    from PIL import Image

    _, out = predicted_with_bbox
    stem = good_image.stem
    obj = (out / f"{stem}_0.obj").read_text().splitlines()
    assert sum(line.startswith("v ") for line in obj) == 4570
    overlay = np.asarray(Image.open(out / f"{stem}_overlay.png"))
    assert overlay.shape == (112, 128, 3)


def test_predict_cli_removes_stale_meshes_of_a_rerun(tiny_checkpoint, good_image, tmp_path):
    """Two given boxes, then one: the stale second mesh goes with the old JSON."""
    stem = good_image.stem
    two = ["predict", str(good_image), "--out", str(tmp_path / "o3"), "--checkpoint",
           str(tiny_checkpoint), "--no-progress", "--bbox", "30,20,60,70"]  # fmt: skip
    assert main([*two, "--bbox", "10,10,40,40"]) == 0
    assert (tmp_path / "o3" / f"{stem}_1.obj").is_file()
    assert main(two) == 0
    assert not (tmp_path / "o3" / f"{stem}_1.obj").exists()
    assert (tmp_path / "o3" / f"{stem}_0.obj").is_file()


def test_predict_cli_refuses_a_bad_bbox_before_any_work(good_image, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["predict", str(good_image), "--out", str(tmp_path), "--bbox"])
    with pytest.raises(SystemExit):  # refused by the parser, before any work
        main(["predict", str(good_image), "--out", str(tmp_path), "--bbox", "1,2,3"])
    assert "expected X,Y,W,H" in capsys.readouterr().err


def test_jaw_line_and_face_frame_outputs(tiny_checkpoint, synth_root):
    from PIL import Image

    from dad3dheads.geometry.euler import matrix_to_euler

    contour = Predictor.load(tiny_checkpoint, flip=False, shift=0)
    fixed = Predictor.load(tiny_checkpoint, flip=False, shift=0, jaw="3d")
    ds = DAD3DHeadsDataset(synth_root, "test", contour.model.assets, image_size=64)
    rec = ds.records[0]
    image = np.asarray(Image.open(ds.dataset_dir / rec.img_path).convert("RGB"))
    (a,) = contour.predict(image, boxes=[rec.bbox], box_kind="head").heads
    (b,) = fixed.predict(image, boxes=[rec.bbox], box_kind="head").heads
    # only the jaw line moves, and only outward onto the mesh's outline; 3d keeps it
    np.testing.assert_allclose(a.landmarks_68[17:], a.landmarks_68_3d[17:])
    np.testing.assert_allclose(b.landmarks_68, b.landmarks_68_3d)
    np.testing.assert_allclose(a.landmarks_68_3d, b.landmarks_68_3d)
    # the reported angles are the face frame's, not the model axes'
    A = contour.model.face_frame()
    np.testing.assert_allclose(a.pose_rotation(), a.rotation_matrix @ A.T)
    want = np.degrees(matrix_to_euler(torch.as_tensor(a.rotation_matrix @ A.T), "dad3d").numpy())
    np.testing.assert_allclose([a.euler_deg[k] for k in ("yaw", "pitch", "roll")], want, atol=1e-6)
    head = a.to_json()
    assert len(head["landmarks_68_3d"]) == 68 and len(head["rotation_matrix_face"]) == 3
    with pytest.raises(ValueError, match="jaw must be one of"):
        Predictor.load(tiny_checkpoint, jaw="silhouette")


def test_predict_cli_runs_the_default_settings_and_backend_torch_the_torch_network(
    tiny_checkpoint, good_image, tmp_path, monkeypatch
):
    """Issue 37: ``dad3d predict`` builds the default Predictor (ONNX, detection at 512 px,
    one thread); ``--backend torch`` the torch network. Issue 39: the command sets torch's
    thread count once, when it makes the predictor; a prediction never changes it."""
    from dad3dheads.inference import predictor as predictor_module
    from dad3dheads.inference.predictor import DEFAULT_SETTINGS

    made: list = []
    init = predictor_module.Predictor.__init__

    def recording_init(self, *args, **kwargs):
        init(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(predictor_module.Predictor, "__init__", recording_init)
    base = ["predict", str(good_image), "--checkpoint", str(tiny_checkpoint), "--no-progress"]
    before = torch.get_num_threads()
    try:
        assert main([*base, "--out", str(tmp_path / "default")]) == 0
        assert torch.get_num_threads() == 1  # the command's process: set at load
        assert main([*base, "--out", str(tmp_path / "torch"), "--backend", "torch"]) == 0
    finally:
        torch.set_num_threads(before)
    default, torch_path = made
    want = {**DEFAULT_SETTINGS, "backend": "onnx", "device": torch.device("cpu")}
    for key, value in want.items():
        assert getattr(default, key) == value, key
    assert default._network is not None and default.torch_threads == 1
    assert torch_path.backend == "torch" and torch_path._network is None
    assert torch_path.detect_max_pixels == DEFAULT_SETTINGS["detect_max_pixels"]

    seen = []

    def detector(image):
        seen.append(torch.get_num_threads())
        return []

    torch.set_num_threads(2)
    try:
        p = Predictor.load(tiny_checkpoint, backend="torch", detector=detector)
        p.predict(np.zeros((64, 64, 3), np.uint8))
        assert torch.get_num_threads() == 2  # never touched: torch_threads is None
        Predictor.load(tiny_checkpoint, backend="torch", torch_threads=1, detector=detector)
        assert torch.get_num_threads() == 1  # set once, when asked, at load
        p.predict(np.zeros((64, 64, 3), np.uint8))
    finally:
        torch.set_num_threads(2)
    assert seen == [2, 1]
