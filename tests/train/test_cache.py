"""The in-memory split cache and batch augmentation move every target exactly with the image."""

import numpy as np
import pytest
import torch

from dad3dheads.data.torch_dataset import (
    DAD3DHeadsDataset,
    batch_heatmaps,
    crop_transform_from_tensor,
)
from dad3dheads.headmodel import assets_from_model, load_head_model
from dad3dheads.train.cache import CachedSplit, augment_batch


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    from dad3dheads.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("cache") / "d"
    synthesize(root, {"train": 6}, SynthConfig(width=96, height=96, antialias=1), progress=False)
    return root


@pytest.fixture(scope="module")
def assets():
    return assets_from_model(load_head_model("open"))


def test_cache_equals_the_per_sample_pipeline_and_is_reused(synth_root, assets, tmp_path):
    ds = DAD3DHeadsDataset(synth_root, "train", assets, image_size=64, normalize=False)
    cached = CachedSplit.build(ds, tmp_path)
    assert len(cached) == 6 and len(list(tmp_path.glob("train-*.pt"))) == 1
    ref = DAD3DHeadsDataset(synth_root, "train", assets, image_size=64, train=False)[3]
    got = cached[3]
    assert got["item_id"] == ref["item_id"]
    for k in ("vertices", "vertices_crop", "landmarks_crop", "rotation", "crop"):
        torch.testing.assert_close(got[k], ref[k])
    # uint8 storage: within half a grey level of the normalised float image
    mean = torch.tensor([0.485, 0.456, 0.406])[:, None, None]
    std = torch.tensor([0.229, 0.224, 0.225])[:, None, None]
    img = (ref["image"] * std + mean) * 255
    assert (got["image"].float() - img).abs().max() <= 0.5 + 1e-3
    again = CachedSplit.build(ds, tmp_path)  # from the file
    torch.testing.assert_close(again.tensors["vertices_crop"], cached.tensors["vertices_crop"])
    with pytest.raises(ValueError, match="normalize=False"):
        CachedSplit.build(DAD3DHeadsDataset(synth_root, "train", assets))
    with pytest.raises(ValueError, match="train=False"):
        CachedSplit.build(DAD3DHeadsDataset(synth_root, "train", assets, train=True))


def test_augmentation_moves_image_targets_and_crop_transform_together():
    S, B = 64, 3
    torch.manual_seed(0)
    pts = torch.rand(B, 5, 2) * 40 + 12
    img = torch.zeros(B, 3, S, S)
    for b in range(B):  # a bright dot under landmark 0
        x, y = pts[b, 0].long()
        img[b, :, y, x] = 255
    pts[:, 0] = pts[:, 0].floor() + 0.5  # the dot's pixel centre
    image_px = torch.rand(B, 7, 2) * 300
    crop = torch.tensor([[10.0, 20.0, 0.2, 3.0, 0.0]] * B, dtype=torch.float64)
    vcrop = torch.stack(
        [crop_transform_from_tensor(crop[b]).apply(image_px[b].double()).float() for b in range(B)]
    )
    batch = {"image": img, "landmarks_crop": pts, "vertices_crop": vcrop, "crop": crop}
    out = augment_batch(
        dict(batch), S, zoom=0.1, shift=0.05, color=0.0, generator=torch.Generator().manual_seed(1)
    )
    for b in range(B):
        # the crop transform still maps image pixels onto the moved targets
        T = crop_transform_from_tensor(out["crop"][b])
        torch.testing.assert_close(T.apply(image_px[b].double()).float(), out["vertices_crop"][b])
        # the dot's brightest pixel is where the moved landmark went
        heat = out["image"][b, 0]
        iy, ix = np.unravel_index(int(heat.argmax()), heat.shape)
        assert abs(ix + 0.5 - float(out["landmarks_crop"][b, 0, 0])) <= 1.0
        assert abs(iy + 0.5 - float(out["landmarks_crop"][b, 0, 1])) <= 1.0
    assert not torch.equal(out["landmarks_crop"], pts)


def test_batch_heatmaps_are_gaussians_at_the_points_zero_where_hidden():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 64, (68, 2))
    vis = rng.uniform(size=68) > 0.2
    got = batch_heatmaps(torch.from_numpy(pts)[None], torch.from_numpy(vis)[None], 64, 4, 2.0)
    c = np.arange(16) + 0.5  # cell centres at stride 4
    gx = np.exp(-((c[None, :] - pts[:, :1] / 4) ** 2) / 8.0)
    gy = np.exp(-((c[None, :] - pts[:, 1:] / 4) ** 2) / 8.0)
    ref = gy[:, :, None] * gx[:, None, :] * vis[:, None, None]
    np.testing.assert_allclose(got[0].numpy(), ref, atol=1e-12)


def test_flip_batch_mirrors_the_scene_with_every_target(synth_root, assets):
    """A flipped sample is the mirror image of its scene: its own model-view and
    projection matrices re-project its vertices, anchor and landmarks onto its
    crop targets, its crop image is the mirrored photo's crop, and its view-frame
    rotation is the original's mirrored (what flip averaging at test time assumes)."""
    from dad3dheads.geometry.projection import (
        MESH_OFFSET,
        model_view_to_vision_rotation,
        project_to_image,
    )
    from dad3dheads.geometry.view import intrinsics_from_projection, to_view_frame
    from dad3dheads.headmodel.symmetry import mirror_maps
    from dad3dheads.preprocess import crop_image
    from dad3dheads.train.cache import flip_batch

    S = 64
    maps = mirror_maps(load_head_model("open").v_template, assets)
    ds = DAD3DHeadsDataset(synth_root, "train", assets, image_size=S, normalize=False)
    b = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    out = flip_batch(b, S, maps, p=1.0)
    assert not torch.equal(out["vertices_crop"], b["vertices_crop"])
    anchor_model = -torch.tensor([MESH_OFFSET], dtype=torch.float64)
    for i in range(len(ds)):
        H = float(b["image_size"][i, 1])
        mv, P = out["model_view"][i].double(), out["projection"][i].double()
        T = crop_transform_from_tensor(out["crop"][i])
        px, _ = project_to_image(out["vertices"][i].double(), mv, P, H)
        torch.testing.assert_close(T.apply(px)[:, :2].float(), out["vertices_crop"][i][:, :2])
        a, _ = project_to_image(anchor_model, mv, P, H)
        torch.testing.assert_close(a[0, :2], out["anchor"][i])
        lmk3d = assets.landmarks68(out["vertices"][i].double()[None])[0]
        lm_px, _ = project_to_image(lmk3d, mv, P, H)
        got = T.apply(lm_px)[:, :2].float()
        # the mirrored landmarks, renumbered, are the mirrored mesh's to within the
        # embedding's asymmetry (0.06 crop px at 64 px)
        assert (got - out["landmarks_crop"][i]).abs().max() < 0.1
        torch.testing.assert_close(model_view_to_vision_rotation(mv).float(), out["rotation"][i])
        torch.testing.assert_close(intrinsics_from_projection(P, H), out["intrinsics"][i])
        # the crop image is the mirrored photo's crop through the mirrored transform
        from PIL import Image

        rec = ds.records[i]
        with Image.open(ds.dataset_dir / rec.img_path) as im:
            photo = np.asarray(im.convert("RGB"))[:, ::-1].copy()
        want = torch.from_numpy(crop_image(photo, T, S).transpose(2, 0, 1))  # 0..1
        torch.testing.assert_close(out["image"][i], want, atol=1e-5, rtol=0)
    M = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64))
    view = to_view_frame(b["rotation"].double(), b["anchor"], b["intrinsics"])
    view_flipped = to_view_frame(out["rotation"].double(), out["anchor"], out["intrinsics"])
    torch.testing.assert_close(view_flipped, M @ view @ M)
    # twice is the identity, p = 0 changes nothing, the input is left as it was
    again = flip_batch(out, S, maps, p=1.0)
    for k in ("image", "vertices", "vertices_crop", "landmarks_crop", "rotation", "crop", "bbox"):
        torch.testing.assert_close(again[k], b[k], msg=k)
    unchanged = flip_batch(b, S, maps, p=0.0)
    assert all(unchanged[k] is b[k] for k in b)
    with pytest.raises(ValueError, match="flip probability"):
        flip_batch(b, S, maps, p=1.5)
