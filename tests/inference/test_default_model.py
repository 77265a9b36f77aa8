"""The shipped default model through ``Predictor`` on synthetic images with known ground truth."""

import numpy as np
import pytest
import torch

from dad3dheads.data.format import read_annotation, read_split
from dad3dheads.geometry.projection import model_view_to_vision_rotation, project_to_image
from dad3dheads.geometry.rotations import rotation_frobenius_error
from dad3dheads.inference import (
    MODELS,
    Predictor,
    default_checkpoint,
    model_checkpoint,
    resolve_checkpoint,
)
from dad3dheads.inference.dataset import predict_dataset
from dad3dheads.inference.tta import infer


@pytest.fixture(scope="module")
def predictor():
    return Predictor.load()


@pytest.fixture(scope="module")
def synth_test(tmp_path_factory):
    from dad3dheads.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("default") / "d"
    synthesize(root, {"test": 8}, SynthConfig(seed=777, antialias=1), progress=False)
    return root


def test_both_models_are_shipped_and_labelled_with_their_terms():
    """The default model saw the 300-W photos and says so; the synthetic one stays
    available by name for users who need a model free of those terms."""
    assert resolve_checkpoint(None) == default_checkpoint() == model_checkpoint("default")
    assert resolve_checkpoint("synthetic") == model_checkpoint("synthetic")
    assert resolve_checkpoint("runs/x/best.ckpt").name == "best.ckpt"
    labels = {}
    for name in MODELS:
        path = model_checkpoint(name)
        assert path.stat().st_size <= 25 * 2**20
        labels[name] = torch.load(path, map_location="cpu", weights_only=False)["dad3d"]["label"]
    assert "300-W" in labels["default"] and "research" in labels["default"]
    assert all("AFLW" in labels[k] for k in ("default", "fast"))
    assert "synthetic data only" in labels["synthetic"] and "300-W" not in labels["synthetic"]
    assert "AFLW" not in labels["synthetic"]
    assert "300-W" in labels["fast"] and "research" in labels["fast"] and "96 px" in labels["fast"]
    assert resolve_checkpoint("fast") == model_checkpoint("fast")
    with pytest.raises(ValueError, match="no shipped model"):
        model_checkpoint("nope")


def test_landmarks_in_image_pixels_match_gt_and_the_benchmark_path(predictor, synth_test):
    from PIL import Image

    m = predictor.model
    sub = predict_dataset(m, synth_test, "test")
    ds_dir = synth_test / "DAD-3DHeadsDataset"
    nmes, poses = [], []
    for rec in read_split(ds_dir, "test"):
        image = np.asarray(Image.open(ds_dir / rec.img_path).convert("RGB"))
        (head,) = predictor.predict(image, boxes=[rec.bbox], box_kind="head").heads
        # the same numbers as the benchmark submission of predict-dataset
        np.testing.assert_allclose(
            head.landmarks_68_3d, np.asarray(sub[rec.item_id]["68_landmarks_2d"]), atol=2e-3
        )
        ann = read_annotation(ds_dir / rec.annotation_path, m.assets.num_vertices)
        lmk3d = m.assets.landmarks68(torch.from_numpy(ann.vertices)[None])[0]
        H = image.shape[0]
        gt, _ = project_to_image(
            lmk3d, torch.from_numpy(ann.model_view), torch.from_numpy(ann.projection), float(H)
        )
        err = np.linalg.norm(head.landmarks_68_3d - gt.numpy(), axis=1).mean()
        nmes.append(100 * err / np.sqrt(rec.bbox[2] * rec.bbox[3]))
        R_gt = model_view_to_vision_rotation(torch.from_numpy(ann.model_view))
        poses.append(
            float(rotation_frobenius_error(torch.from_numpy(head.rotation_matrix), R_gt.double()))
        )
    # Measured on these 8 images (seed 777) with the shipped default model (issue 35's,
    # trained with AFLW's large-pose photos): NME 2.6981, pose error 0.0900 (the model
    # before it: 2.1800, 0.0658; the synthetic heads are where it lost), printed by
    #   pytest -s tests/inference/test_default_model.py -k benchmark_path
    # The bounds are ~1.17x those, so a 20 % regression fails. (docs/results.md and
    # docs/experiments.md give the model's figures on larger splits.)
    print(
        f"default model on 8 synthetic images: NME {np.mean(nmes):.4f}, pose {np.mean(poses):.4f}"
    )
    assert np.mean(nmes) < 3.16, nmes
    assert np.mean(poses) < 0.105, poses


def _four_crops(predictor, synth_test):
    """The default model, its crop size, a batch of four test crops and their one-pass
    prediction: the reference the test-time-augmentation tests map back to."""
    from dad3dheads.data.torch_dataset import DAD3DHeadsDataset

    m = predictor.model
    S = m.image_size
    ds = DAD3DHeadsDataset(synth_test, "test", m.assets, image_size=S, targets=False)
    b = torch.utils.data.default_collate([ds[i] for i in range(4)])
    return m, S, b, infer(m, b["image"], b["crop"], b["image_size"])


def test_zoom_averaging_maps_each_pass_back_to_the_crop(predictor, synth_test):
    """A crop zoomed out by 0.5 and read with a 2x test-time zoom sees the original
    crop again (resampled twice): its prediction, in its own crop, is the
    original's moved by ``q' = 0.5 (q - S/2) + S/2``, and the camera-frame
    rotation (which places the crop in the image) is the same."""
    from dad3dheads.inference.tta import zoom_crops

    m, S, b, base = _four_crops(predictor, synth_test)
    size = b["image_size"]
    crop = b["crop"].clone()
    crop[:, 2] *= 0.5
    crop[:, 3:5] = crop[:, 3:5] * 0.5 + 0.25 * S
    back = infer(m, zoom_crops(b["image"], 0.5), crop, size, zooms=(2.0,))
    expect = 0.5 * (base.crop_points[..., :2] - S / 2) + S / 2
    err = (back.crop_points[..., :2] - expect).norm(dim=-1).mean()
    # the mapping is exact; what differs is the network on a twice-resampled crop
    assert err < 0.01 * S, err
    # R_cam = R_ray @ R_net: with the crop placed right, both passes see the same
    # viewing ray, so the camera-frame rotations differ exactly as the network's do
    cam = rotation_frobenius_error(back.rotation, base.rotation)
    net = rotation_frobenius_error(back.rotation_net, base.rotation_net)
    assert (cam - net).abs().max() < 0.02, (cam, net)
    assert cam.mean() < 0.1


def test_shift_averaging_maps_each_pass_back_to_the_crop(predictor, synth_test):
    """A crop shifted by d and read with a test-time shift of -d sees the original
    crop again (less a border strip): its prediction, in its own crop, is the
    original's moved by d, and the camera-frame rotation is the same."""
    from dad3dheads.inference.tta import zoom_crops

    m, S, b, base = _four_crops(predictor, synth_test)
    size = b["image_size"]
    d = (5.0, -3.0)
    crop = b["crop"].clone()
    crop[:, 3:5] += torch.tensor(d, dtype=crop.dtype)
    back = infer(m, zoom_crops(b["image"], 1.0, d), crop, size, shifts=((-d[0], -d[1]),))
    expect = base.crop_points[..., :2] + torch.tensor(d)
    err = (back.crop_points[..., :2] - expect).norm(dim=-1).mean()
    assert err < 0.01 * S, err
    # a wrong sign would put the mesh 2 |d| (11.7 px) away; the rotation moves with the
    # network's own shift sensitivity (0.054 for issue 35's default, 0.03 before it)
    cam = rotation_frobenius_error(back.rotation, base.rotation)
    assert cam.mean() < 0.1, cam
