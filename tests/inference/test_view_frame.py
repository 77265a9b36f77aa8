"""The viewing-ray correction end to end: GT-consistent outputs give the GT camera rotation."""

import json

import numpy as np
import pytest
import torch

from dad3dheads.cli.main import main
from dad3dheads.data.torch_dataset import DAD3DHeadsDataset
from dad3dheads.geometry.rotations import rotation_frobenius_error
from dad3dheads.geometry.view import ray_rotation, to_view_frame
from dad3dheads.inference import Predictor
from dad3dheads.inference.tta import infer
from dad3dheads.model.checkpoint import load_model as load_checkpoint


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    from dad3dheads.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("view") / "d"
    synthesize(root, {"test": 4}, SynthConfig(width=160, height=120, antialias=1), progress=False)
    return root


def test_camera_rotation_of_gt_view_outputs_is_the_gt_rotation(tiny_view_checkpoint, synth_root):
    """Rotation = GT view-frame rotation, translation = GT anchor, log focal = GT: the
    module's camera rotation must then be the dataset's rotation (up to the principal
    point, which the module takes at the image centre: checked against GT intrinsics)."""
    m = load_checkpoint(tiny_view_checkpoint)
    S = m.image_size
    ds = DAD3DHeadsDataset(synth_root, "test", m.assets, image_size=S)
    b = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    Rv = to_view_frame(b["rotation"].double(), b["anchor"].double(), b["intrinsics"].double())
    crop = b["crop"]
    anchor_crop = (b["anchor"] - crop[:, 0:2]) * crop[:, 2:3] + crop[:, 3:5]
    f = b["intrinsics"][:, 0]
    log_focal = torch.log(f * crop[:, 2] / S)[:, None]
    R, f_used = m.camera_rotation(Rv, anchor_crop / S * 2 - 1, log_focal, crop, b["image_size"])
    # the same composition with the GT principal point reproduces the GT exactly
    k = b["intrinsics"].clone()
    k[:, 1] = k[:, 0]  # the synthetic camera has fx == fy
    exact = ray_rotation(b["anchor"], k) @ Rv
    assert rotation_frobenius_error(exact, b["rotation"].double()).max() < 1e-6
    # the image-centre principal point costs little (the synthesiser jitters it by ~1 %)
    assert rotation_frobenius_error(R, b["rotation"].double()).max() < 0.05
    assert torch.allclose(f_used, f)
    # and a camera-frame model would be off by the whole off-axis angle
    assert rotation_frobenius_error(Rv, b["rotation"].double()).mean() > 0.02


def test_predictor_reports_the_focal_length_and_uses_a_given_one(tiny_view_checkpoint, synth_root):
    from PIL import Image

    ds = DAD3DHeadsDataset(synth_root, "test", load_checkpoint(tiny_view_checkpoint).assets)
    rec = ds.records[0]
    image = np.asarray(Image.open(ds.dataset_dir / rec.img_path).convert("RGB"))
    est = Predictor.load(tiny_view_checkpoint).predict(image, [rec.bbox], box_kind="head")
    given = Predictor.load(tiny_view_checkpoint, focal_length=400.0).predict(
        image, [rec.bbox], box_kind="head"
    )
    (h_est,), (h_giv,) = est.heads, given.heads
    assert h_est.focal_length > 0 and h_giv.focal_length == 400.0
    # the same network output; only the viewing-ray correction differs
    np.testing.assert_allclose(h_est.vertices, h_giv.vertices)
    t = torch.tensor([h_giv.translation[:2]], dtype=torch.float64)
    anchor = h_giv.crop.invert((t + 1) / 2 * 64)[0]  # the head's anchor in image pixels

    def view(h):
        k = torch.tensor([h.focal_length, h.focal_length, 80.0, 60.0], dtype=torch.float64)
        return to_view_frame(torch.from_numpy(h.rotation_matrix), anchor, k)

    R_view, R_est_view = view(h_giv), view(h_est)
    np.testing.assert_allclose(R_view.numpy(), R_est_view.numpy(), atol=1e-5)
    assert h_est.to_json()["focal_length"] == round(h_est.focal_length, 2)
    with pytest.raises(ValueError, match="focal_length"):
        Predictor.load(tiny_view_checkpoint, focal_length=-1.0)


def test_predict_dataset_focal_option(tiny_view_checkpoint, synth_root, tmp_path, capsys):
    args = ["predict-dataset", "--checkpoint", str(tiny_view_checkpoint), "--dataset"]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main([*args, str(synth_root), "--split", "test", "--out", str(a)]) == 0
    assert main([*args, str(synth_root), "--split", "test", "--out", str(b), "--focal", "90"]) == 0
    ea, eb = json.loads(a.read_text()), json.loads(b.read_text())
    k = next(iter(ea))
    assert ea[k]["68_landmarks_2d"] == eb[k]["68_landmarks_2d"]
    assert ea[k]["rotation_matrix"] != eb[k]["rotation_matrix"]
    with pytest.raises(SystemExit):
        main([*args, str(synth_root), "--out", str(b), "--focal", "-3"])
    assert "--focal: must lie in" in capsys.readouterr().err
    c = tmp_path / "c.json"
    assert (
        main([*args, str(synth_root), "--split", "test", "--out", str(c), "--zoom", "0.9,1.1"]) == 0
    )
    ec = json.loads(c.read_text())
    assert ec[k]["68_landmarks_2d"] != ea[k]["68_landmarks_2d"]
    for bad, why in (("1,x", "comma-separated zoom factors"), ("0.1", "must lie in [0.5, 2]")):
        with pytest.raises(SystemExit):
            main([*args, str(synth_root), "--out", str(c), "--zoom", bad])
        assert why in capsys.readouterr().err


def test_flip_averaging_is_exact_for_a_mirror_symmetric_network(tiny_view_checkpoint, synth_root):
    """The mirror map and the un-flipping: on a crop and its mirror image, the
    flip-averaged prediction of one is the mirror of the other's."""
    m = load_checkpoint(tiny_view_checkpoint)
    S = m.image_size
    ds = DAD3DHeadsDataset(synth_root, "test", m.assets, image_size=S)
    b = torch.utils.data.default_collate([ds[0]])
    mirrored = b["image"].flip(-1)
    crop = b["crop"]
    size = b["image_size"]
    one = infer(m, b["image"], crop, size, flip=True)
    two = infer(m, mirrored, crop, size, flip=True)
    mm, _ = m.flip_maps()
    back = two.crop_points[:, mm]
    back[..., 0] = S - back[..., 0]
    torch.testing.assert_close(one.crop_points, back, atol=1e-3, rtol=0)
    M = torch.diag(torch.tensor([-1.0, 1.0, 1.0]))
    torch.testing.assert_close(one.rotation_net, M @ two.rotation_net @ M, atol=1e-5, rtol=0)
    # the mirror map is an involution pairing vertices at mirror positions (within 1 mm)
    assert torch.equal(mm[mm], torch.arange(len(mm)))
    t = m.layer.v_template.T
    torch.testing.assert_close(t[mm] * torch.tensor([-1.0, 1.0, 1.0]), t, atol=1e-3, rtol=0)
    # without flip, the network's own output
    plain = infer(m, b["image"], crop, size)
    assert not torch.allclose(plain.crop_points, one.crop_points)


def test_landmark_sources_and_their_mirror_map(tiny_view_checkpoint, synth_root):
    m = load_checkpoint(tiny_view_checkpoint)
    S = m.image_size
    ds = DAD3DHeadsDataset(synth_root, "test", m.assets, image_size=S)
    b = torch.utils.data.default_collate([ds[0], ds[1]])
    args = (b["image"], b["crop"], b["image_size"])
    mesh, head, fused = (infer(m, *args, landmarks=k).landmarks for k in ("mesh", "head", "fused"))
    torch.testing.assert_close(fused, (mesh + head) / 2)
    torch.testing.assert_close(mesh, m.landmarks68(infer(m, *args).crop_points[..., :2]))
    # the iBUG 68 left/right pairs: jaw 0<->16, brows 17<->26, eyes 36<->45, mouth 48<->54
    lm = m.flip_maps()[1].tolist()
    assert lm[0] == 16 and lm[17] == 26 and lm[36] == 45 and lm[48] == 54 and lm[30] == 30
    with pytest.raises(ValueError, match="landmarks must be one of"):
        infer(m, *args, landmarks="heatmap")


def test_flip_falls_back_to_one_pass_for_an_asymmetric_template(
    tiny_view_checkpoint, synth_root, caplog
):
    m = load_checkpoint(tiny_view_checkpoint)
    S = m.image_size
    ds = DAD3DHeadsDataset(synth_root, "test", m.assets, image_size=S)
    b = torch.utils.data.default_collate([ds[0]])
    with torch.no_grad():
        m.layer.v_template[0, :50] += 0.02  # 2 cm: no longer left/right symmetric
    with caplog.at_level("WARNING"):
        flipped = infer(m, b["image"], b["crop"], b["image_size"], flip=True)
    assert "flip averaging is off" in caplog.text and m.flip_maps() is None
    plain = infer(m, b["image"], b["crop"], b["image_size"], flip=False)
    torch.testing.assert_close(flipped.crop_points, plain.crop_points)


def test_a_focal_length_for_a_camera_frame_model_is_reported_unused(tiny_checkpoint, caplog):
    with caplog.at_level("WARNING"):
        p = Predictor.load(tiny_checkpoint, focal_length=500.0)
    assert "focal_length is unused" in caplog.text and not p.model.view_frame


def test_zoom_crops_moves_pixels_about_the_centre_with_black_borders():
    from dad3dheads.inference.tta import zoom_crops
    from dad3dheads.preprocess import normalize_images

    S = 32
    img = torch.zeros(1, 3, S, S)
    img[..., 20, 24] = 1.0  # a white dot at pixel (x 24, y 20): centre (24.5, 20.5)
    out = zoom_crops(normalize_images(img), 0.5)
    white = out[0, 0] - out[0, 0].min()
    y, x = torch.nonzero(white == white.max())[0].tolist()
    # q = z (p - S/2) + S/2 for the pixel centre, then back to the pixel index
    assert (x, y) == (int(0.5 * (24.5 - 16) + 16), int(0.5 * (20.5 - 16) + 16))
    # the border is black in pixel terms (normalised black, not 0)
    torch.testing.assert_close(out[0, :, 0, 0], normalize_images(torch.zeros(3, 1, 1))[:, 0, 0])


def _one_crop(checkpoint, root):
    """The module, the inputs of ``infer`` for one test crop, and its one-pass result."""
    m = load_checkpoint(checkpoint)
    ds = DAD3DHeadsDataset(root, "test", m.assets, image_size=m.image_size)
    b = torch.utils.data.default_collate([ds[0]])
    args = (b["image"], b["crop"], b["image_size"])
    return m, args, infer(m, *args)


def test_identical_zoom_passes_average_to_one_pass(tiny_view_checkpoint, synth_root):
    m, args, base = _one_crop(tiny_view_checkpoint, synth_root)
    twice = infer(m, *args, zooms=(1.0, 1.0))
    torch.testing.assert_close(twice.crop_points, base.crop_points, atol=1e-3, rtol=0)
    torch.testing.assert_close(twice.rotation, base.rotation, atol=1e-5, rtol=0)
    assert not torch.allclose(infer(m, *args, zooms=(0.9, 1.1)).crop_points, base.crop_points)
    with pytest.raises(ValueError, match="zooms"):
        infer(m, *args, zooms=(3.0,))


def test_shift_views_average_and_are_checked(tiny_view_checkpoint, synth_root):
    from dad3dheads.inference.tta import diagonal_shifts

    m, args, base = _one_crop(tiny_view_checkpoint, synth_root)
    same = infer(m, *args, shifts=((0, 0), (0, 0)))
    torch.testing.assert_close(same.crop_points, base.crop_points, atol=1e-3, rtol=0)
    torch.testing.assert_close(same.rotation, base.rotation, atol=1e-5, rtol=0)
    shifted = infer(m, *args, shifts=diagonal_shifts(3))
    assert not torch.allclose(shifted.crop_points, base.crop_points)
    assert diagonal_shifts(0) == ((0.0, 0.0),)
    assert diagonal_shifts(2) == ((0, 0), (2, 2), (-2, -2), (2, -2), (-2, 2))
    for bad in ((), ((1.0,),), ((0.0, 99.0),)):
        with pytest.raises(ValueError, match="shifts"):
            infer(m, *args, shifts=bad)
    with pytest.raises(ValueError, match="shift"):
        diagonal_shifts(-1)
