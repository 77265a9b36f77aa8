"""Mixed supervision: 2D-only real-photo samples beside 3D ones, per-sample loss masks,
mixed batches, coefficient bounds."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dad3dheads.data.boxes import face_to_head_box, landmarks_to_face_box
from dad3dheads.data.landmarks2d import Landmark2DDataset, read_landmark_json
from dad3dheads.data.torch_dataset import DAD3DHeadsDataset, batch_heatmaps, in_crop
from dad3dheads.headmodel import assets_from_model, load_head_model
from dad3dheads.train.cache import CachedSplit, MixedBatchSampler
from dad3dheads.train.config import load_config
from dad3dheads.train.module import DAD3DLightning
from tests.helpers import SMALL_MODEL


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    from dad3dheads.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("mixed") / "d"
    synthesize(
        root, {"train": 4, "val": 4}, SynthConfig(width=96, height=96, antialias=1), progress=False
    )
    return root


@pytest.fixture(scope="module")
def faces_json(tmp_path_factory, synth_root):
    """2D samples: the synthetic images with their projected landmarks as 'annotations'."""
    from PIL import Image

    assets = assets_from_model(load_head_model("open"))
    ds = DAD3DHeadsDataset(synth_root, "train", assets, image_size=64, normalize=False)
    out = []
    for i in range(len(ds)):
        s = ds[i]
        pts = s["crop"]  # landmarks in image pixels: invert the crop
        from dad3dheads.data.torch_dataset import crop_transform_from_tensor

        img_pts = crop_transform_from_tensor(pts).invert(s["landmarks_crop"].double())
        out.append(
            {
                "image": str(ds.dataset_dir / ds.records[i].img_path),
                "landmarks_68": img_pts.numpy().tolist(),
                "visible": [j != 40 for j in range(68)],
            }
        )
        with Image.open(ds.dataset_dir / ds.records[i].img_path) as im:
            assert im.size == (96, 96)
    path = tmp_path_factory.mktemp("faces") / "faces.json"
    path.write_text(json.dumps(out))
    return path


def test_landmark2d_dataset_crops_like_predict_and_weights_points(faces_json):
    samples = read_landmark_json(faces_json)
    samples[1].face_box = (20.0, 20.0, 40.0, 40.0)
    ds = Landmark2DDataset(samples, 64, jaw_weight=0.25)
    a, b = ds[0], ds[1]
    # no detector box: the head box comes from the landmarks' face box
    want = face_to_head_box(landmarks_to_face_box(samples[0].landmarks))
    assert torch.allclose(a["bbox"], torch.tensor(want, dtype=torch.float64))
    assert torch.allclose(
        b["bbox"], torch.tensor(face_to_head_box((20, 20, 40, 40)), dtype=torch.float64)
    )
    from dad3dheads.data.torch_dataset import crop_transform_from_tensor

    back = crop_transform_from_tensor(a["crop"]).invert(a["landmarks_crop"].double())
    assert torch.allclose(back, torch.as_tensor(samples[0].landmarks), atol=1e-4)
    w = a["point_weight"]
    assert torch.allclose(w[:17], torch.full((17,), 0.25)) and w[40] == 0 and w[41] == 1
    with pytest.raises(ValueError, match="jaw_weight"):
        Landmark2DDataset(samples, 64, jaw_weight=2)


def test_build_2d_fits_3d_split_keys_and_mixed_batches(synth_root, faces_json, tmp_path):
    assets = assets_from_model(load_head_model("open"))
    three = CachedSplit.build(
        DAD3DHeadsDataset(synth_root, "train", assets, image_size=64, normalize=False)
    )
    ds2 = Landmark2DDataset(read_landmark_json(faces_json), 64)
    calls = []

    def pose(points, weights):
        calls.append(points.shape)
        return torch.eye(3, dtype=torch.float64).expand(len(points), 3, 3) * -1

    two = CachedSplit.build_2d(ds2, assets.num_vertices, tmp_path, pose=pose, pose_weight=0.5)
    assert calls == [(4, 68, 2)]
    for k, v in three.tensors.items():
        assert two.tensors[k].shape[1:] == v.shape[1:] and two.tensors[k].dtype == v.dtype, k
    assert (two.tensors["sample_3d"] == 0).all() and (three.tensors["sample_3d"] == 1).all()
    assert (two.tensors["rotation_weight"] == 0.5).all()
    assert (two.tensors["rotation"] == -torch.eye(3)).all()
    again = CachedSplit.build_2d(ds2, assets.num_vertices, tmp_path, pose=pose, pose_weight=0.5)
    assert len(calls) == 1  # from the cache file
    torch.testing.assert_close(again.tensors["landmarks_crop"], two.tensors["landmarks_crop"])
    both = CachedSplit.concat([three, two])
    sampler = MixedBatchSampler(len(three), len(two), batch_size=3, second=1, seed=0)
    batches = list(sampler)
    assert len(batches) == len(sampler) == 2
    firsts = sorted(i for b in batches for i in b[:2])
    assert firsts == [0, 1, 2, 3]  # every 3D sample once per epoch
    assert all(4 <= b[2] < 8 for b in batches)
    seconds = [b[2] for _ in range(3) for b in sampler]
    assert sorted(set(seconds)) == [4, 5, 6, 7]  # the 2D part is cycled through
    assert len(both) == 8
    with pytest.raises(ValueError, match="room"):
        MixedBatchSampler(4, 4, 3, 3)


def _batch(root, m, n=3):
    S = m.cfg.model.image_size
    ds = DAD3DHeadsDataset(root, "train", m.assets, image_size=S)
    b = torch.utils.data.default_collate([ds[i] for i in range(n)])
    visible = in_crop(b["landmarks_crop"], S)
    b["landmarks_visible"] = visible
    b["heatmaps"] = batch_heatmaps(b["landmarks_crop"], visible, S, 4, 2.0)
    for k in ("sample_3d", "rotation_weight"):
        b[k] = torch.ones(n)
    b["point_weight"] = torch.ones(n, 68)
    return b


def test_2d_samples_never_reach_the_3d_losses(synth_root):
    """Appending 2D-only samples with garbage 3D targets leaves every 3D term as it was
    for the 3D samples alone; the 2D terms do see them."""
    torch.manual_seed(0)
    m = DAD3DLightning(
        load_config(
            None,
            [
                *SMALL_MODEL,
                "model.rotation_frame=view",
                "loss.rotation=3",
                "loss.mesh_landmarks=0.1",
            ],
        ).to_dict()
    )
    m.eval()
    b3 = _batch(synth_root, m)
    b3 = {k: v for k, v in b3.items() if torch.is_tensor(v)}
    extra = {k: v.clone() for k, v in b3.items()}
    g = torch.Generator().manual_seed(1)
    extra["vertices"] = torch.randn(extra["vertices"].shape, generator=g)
    extra["vertices_crop"] = torch.randn(extra["vertices_crop"].shape, generator=g) * 100
    extra["intrinsics"] = extra["intrinsics"] * 3
    extra["sample_3d"] = torch.zeros(3)
    extra["rotation_weight"] = torch.zeros(3)
    extra["landmarks_crop"] = extra["landmarks_crop"] + 5
    mixed = {k: torch.cat([b3[k], extra[k]]) for k in b3}
    with torch.no_grad():
        t3, *_ = m._losses(b3)
        tm, *_ = m._losses(mixed)
    for k in ("vertices_3d", "reprojection", "rotation", "focal"):
        torch.testing.assert_close(tm[k], t3[k], rtol=1e-4, atol=1e-6)
    for k in ("landmarks", "mesh_landmarks"):
        assert not torch.allclose(tm[k], t3[k])


def test_point_weights_mask_the_2d_terms(synth_root):
    torch.manual_seed(0)
    m = DAD3DLightning(load_config(None, [*SMALL_MODEL, "loss.mesh_landmarks=0.1"]).to_dict())
    m.eval()
    b = _batch(synth_root, m)
    with torch.no_grad():
        base, *_ = m._losses(b)
        moved = dict(b)
        moved["landmarks_crop"] = b["landmarks_crop"].clone()
        moved["landmarks_crop"][:, :17] += 20.0  # only the jaw moves...
        moved["point_weight"] = torch.ones(3, 68)
        moved["point_weight"][:, :17] = 0.0  # ...and is weighted out
        got, *_ = m._losses(moved)
    inner = torch.ones(3, 68)
    inner[:, :17] = 0
    b2 = dict(b)
    b2["point_weight"] = inner
    with torch.no_grad():
        want, *_ = m._losses(b2)
    for k in ("landmarks", "mesh_landmarks"):
        torch.testing.assert_close(got[k], want[k])
        assert not torch.allclose(got[k], base[k])


def test_bounded_coefficients_on_out_of_distribution_images():
    """The shipped model on noise and on a cat: every shape / expression / jaw value within
    the head model's bounds, and no vertex far outside the head."""
    from skimage import data as skdata

    from dad3dheads.headmodel import coefficient_bounds
    from dad3dheads.inference import Predictor

    pred = Predictor.load(flip=False, shift=0)
    module = pred.model
    cat = skdata.chelsea()
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (200, 240, 3), dtype=np.uint8)
    stripes = np.zeros((160, 160, 3), np.uint8)
    stripes[:, ::6] = 255
    images = [cat, noise, stripes]
    res = pred.predict_many(images, [[(20, 20, 120, 120)]] * 3)
    data = load_head_model("open")
    b = coefficient_bounds(data, module.layer.num_shape, module.layer.num_expression)
    template = torch.as_tensor(data.v_template)
    radius = (template - template.mean(0)).norm(dim=1).max().item()
    for r in res:
        (h,) = r.heads
        shape, expr, jaw = (np.asarray(h.params[k]) for k in ("shape", "expression", "jaw"))
        assert (shape >= b.shape_low - 1e-6).all() and (shape <= b.shape_high + 1e-6).all()
        assert (expr >= -1e-6).all() and (expr <= 1 + 1e-6).all()
        assert (jaw >= b.jaw_low - 1e-6).all() and (jaw <= b.jaw_high + 1e-6).all()
        mesh = torch.as_tensor(h.mesh_vertices)
        spread = (mesh - mesh.mean(0)).norm(dim=1).max().item()
        assert spread < 1.5 * radius, spread


def test_network_clamps_and_reports_raw_values():
    m = DAD3DLightning(load_config(None, SMALL_MODEL).to_dict())
    net = m.net
    k = net.coef_low.shape[0]
    assert k == m.spec.slices()["jaw"].stop
    with torch.no_grad():
        last = net.params_head[-1]
        last.bias[:k] = 50.0  # every coefficient far beyond its bound
        out = net(torch.zeros(2, 3, 64, 64))
    assert (out.params[:, :k] <= net.coef_high + 1e-6).all()
    assert out.params_raw is not None and (out.params_raw[:, :k] > 40).all()
    m2 = DAD3DLightning(
        load_config(None, [*SMALL_MODEL, "model.bound_coefficients=false"]).to_dict()
    )
    assert m2.net.coef_low is None


def test_real_data_config_is_validated():
    with pytest.raises(ValueError, match=r"data\.real_train=x\.json': .* needs data\.cache"):
        load_config(None, ["data.real_train=x.json"])
    with pytest.raises(ValueError, match=r"data\.real_val=x\.json': .* needs data\.cache"):
        load_config(None, ["data.real_val=x.json"])
    with pytest.raises(ValueError, match="real_share"):
        load_config(None, ["data.cache=true", "data.real_share=1.5"])
    with pytest.raises(ValueError, match="leaves no room"):
        load_config(None, ["data.cache=true", "data.real_train=x.json", "data.real_share=0.01"])
    with pytest.raises(ValueError, match=r"needs data\.real_val"):
        load_config(None, ["trainer.monitor=val_real/nme51"])
    with pytest.raises(ValueError, match="real_pose_weight"):
        load_config(None, ["data.real_pose_weight=-1"])


def test_head_yaw_reads_our_convention_and_flip_negates_the_yaw_label():
    import math

    from dad3dheads.geometry.euler import euler_to_matrix
    from dad3dheads.train.augment import flip_batch
    from dad3dheads.train.module import head_yaw

    angles = torch.tensor([[0.7, 0.2, -0.1], [-1.2, -0.3, 0.25]], dtype=torch.float64)
    R = euler_to_matrix(angles, "dad3d").requires_grad_(True)
    y = head_yaw(R)
    torch.testing.assert_close(y, angles[:, 0])
    y.sum().backward()
    assert torch.isfinite(R.grad).all()
    n = 4
    batch = {
        "image": torch.rand(n, 3, 8, 8),
        "yaw": torch.tensor([0.5, -0.2, 1.0, math.pi / 3]),
        "landmarks_crop": torch.rand(n, 68, 2) * 8,
    }
    maps = (torch.arange(10), torch.arange(68).flip(0))
    out = flip_batch(batch, 8, maps, p=1.0, eligible=torch.tensor([True, False, True, False]))
    torch.testing.assert_close(out["yaw"], torch.tensor([-0.5, -0.2, -1.0, math.pi / 3]))


def test_optional_targets_join_splits_that_lack_them():
    a = CachedSplit({"x": torch.zeros(2, 3)}, ["a0", "a1"])
    b = CachedSplit(
        {
            "x": torch.ones(1, 3),
            "yaw": torch.ones(1),
            "yaw_weight": torch.ones(1),
            "yaw_beyond": torch.zeros(1),
        },
        ["b0"],
    )
    with pytest.raises(ValueError, match="cannot join"):
        CachedSplit.concat([a, CachedSplit({"z": torch.ones(1, 3)}, ["c0"])])
    both = CachedSplit.concat([a, b])
    assert both.tensors["yaw_weight"].tolist() == [0.0, 0.0, 1.0]
    assert b.with_optional() is b


def test_several_real_files_and_their_monitor_are_validated():
    from dad3dheads.train.config import real_files

    assert real_files(" a.json, b.json ,") == ["a.json", "b.json"] and real_files(None) == []
    base = ["data.cache=true", "data.real_val=a.json,b.json"]
    assert load_config(None, [*base, "trainer.monitor=val_real2/select"]).trainer.monitor
    with pytest.raises(ValueError, match=r"at least 3 file\(s\)"):
        load_config(None, [*base, "trainer.monitor=val_real3/select"])
    with pytest.raises(ValueError, match=r"loss\.yaw"):
        load_config(None, ["loss.yaw=-1"])


def test_a_yaw_label_replaces_the_fitted_pose(faces_json, tmp_path):
    samples = read_landmark_json(faces_json)
    samples[0].yaw_deg, samples[1].yaw_deg, samples[1].yaw_beyond_90 = -40.0, 95.0, True
    ds = Landmark2DDataset(samples, 64)

    seen = []

    def pose(points, weights):
        seen.append(len(points))
        return -torch.eye(3, dtype=torch.float64).expand(len(points), 3, 3)

    two = CachedSplit.build_2d(ds, 100, tmp_path, pose=pose, pose_weight=0.5)
    assert seen == [2]  # only the faces without a yaw label are fitted
    assert (two.tensors["rotation"][:2] == torch.eye(3)).all()
    assert (two.tensors["rotation"][2:] == -torch.eye(3)).all()
    assert two.tensors["rotation_weight"].tolist() == [0.0, 0.0, 0.5, 0.5]
    assert two.tensors["yaw_weight"].tolist() == [1.0, 1.0, 0.0, 0.0]
    assert two.tensors["yaw_beyond"].tolist() == [0.0, 1.0, 0.0, 0.0]
    torch.testing.assert_close(two.tensors["yaw"][:2], torch.deg2rad(torch.tensor([40.0, -95.0])))
