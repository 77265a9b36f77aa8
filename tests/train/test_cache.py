"""The in-memory split cache and batch augmentation move every target exactly with the image."""

import numpy as np
import pytest
import torch

from dad3dheads.data.torch_dataset import (
    DAD3DHeadsDataset,
    batch_heatmaps,
    crop_transform_from_tensor,
    gaussian_heatmaps,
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


def test_batch_heatmaps_equal_the_dataset_heatmaps():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 64, (68, 2)).astype(np.float32)
    vis = rng.uniform(size=68) > 0.2
    ref = gaussian_heatmaps(pts, vis.astype(np.float32), 64, 4, 2.0)
    got = batch_heatmaps(torch.from_numpy(pts)[None], torch.from_numpy(vis)[None], 64, 4, 2.0)
    np.testing.assert_allclose(got[0].numpy(), ref, atol=1e-6)
