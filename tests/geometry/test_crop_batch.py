"""CropBatch: the batched crop transform, bit for bit the arithmetic it replaced."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from dad3dheads.benchmark.metrics import nme, nme_batch
from dad3dheads.data.torch_dataset import crop_transform_from_tensor, crop_transform_to_tensor
from dad3dheads.errors import InputError
from dad3dheads.geometry.crop import CropBatch, CropTransform
from dad3dheads.geometry.projection import MESH_OFFSET, weak_perspective_to_crop
from dad3dheads.headmodel.posing import pose_vertices as pose
from dad3dheads.model.regressor import HeadRegressor, pose_to_crop


def _transforms(B: int = 4, seed: int = 0) -> list[CropTransform]:
    g = np.random.default_rng(seed)
    return [
        CropTransform(
            origin=(float(g.uniform(-50, 400)), float(g.uniform(-50, 400))),
            scale=float(g.uniform(0.2, 3.0)),
            pad=(float(g.integers(0, 40)), float(g.integers(0, 40))),
        )
        for _ in range(B)
    ]


def _packed(transforms: list[CropTransform]) -> torch.Tensor:
    return torch.stack([crop_transform_to_tensor(t) for t in transforms])


def test_packed_layout_and_items():
    ts = _transforms()
    packed = _packed(ts)
    c = CropBatch.from_packed(packed)
    assert torch.equal(c.packed(), packed)
    assert torch.equal(CropBatch.stack(ts).packed(), packed)
    assert CropBatch.of(c) is c and torch.equal(CropBatch.of(packed).packed(), packed)
    assert len(c) == len(ts)
    for b, t in enumerate(ts):
        assert c[b] == crop_transform_from_tensor(packed[b]) == t
    assert c.origin.shape == (4, 2) and c.scale.shape == (4,) and c.pad.shape == (4, 2)
    assert c.to(dtype=torch.float32).scale.dtype == torch.float32
    with pytest.raises(InputError, match=r"\(B, 5\)"):
        CropBatch.from_packed(packed[:, :4])


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("dim", [2, 3])
def test_apply_invert_match_crop_transform_bitwise(dtype, dim):
    ts = _transforms()
    c = CropBatch.stack(ts)
    pts = (torch.rand(4, 50, dim, dtype=torch.float64) * 500 - 50).to(dtype)
    fwd, back = c.apply(pts), c.invert(pts)
    assert fwd.dtype == dtype and back.dtype == dtype
    for b, t in enumerate(ts):
        assert torch.equal(fwd[b], t.apply(pts[b]))
        assert torch.equal(back[b], t.invert(pts[b]))
    p64 = pts.double()
    torch.testing.assert_close(c.invert(c.apply(p64)), p64)


def test_batch_ops_match_the_hand_indexed_formulas():
    packed = _packed(_transforms())
    c = CropBatch.from_packed(packed)
    W = torch.tensor([640.0, 500.0, 321.0, 1024.0], dtype=torch.float64)
    S = 64
    old = packed.clone()
    old[:, 0] = W - old[:, 0]
    old[:, 3] = S - old[:, 3]
    assert torch.equal(c.mirrored(W, S).packed(), old)

    s = 1 + 0.1 * (torch.rand(4) * 2 - 1)
    t = 0.05 * S * (torch.rand(4, 2) * 2 - 1)
    old = packed.clone()
    s64, t64, half = s.double(), t.double(), S / 2
    old[:, 2] = old[:, 2] * s64
    old[:, 3:5] = old[:, 3:5] * s64[:, None] + (1 - s64[:, None]) * half + t64
    assert torch.equal(c.then_zoom(s, t, S).packed(), old)

    old = packed.clone()
    old[:, 2:5] = old[:, 2:5] * 0.5
    assert torch.equal(c.resized(0.5).packed(), old)


def test_anchor_to_image_matches_the_packed_formula():
    packed = _packed(_transforms())
    anchor = torch.rand(4, 2) * 2 - 1
    S = 128
    pixel = (anchor.to(torch.float64) + 1.0) / 2.0 * S
    old = (pixel - packed[:, 3:5]) / packed[:, 2:3] + packed[:, 0:2]
    fake = SimpleNamespace(image_size=S)
    for crop in (packed, CropBatch.from_packed(packed)):
        assert torch.equal(HeadRegressor.anchor_to_image(fake, anchor, crop), old)  # type: ignore[arg-type]
    # the training target is its inverse (train/module.py _anchor_target)
    back = CropBatch.from_packed(packed).apply(old[:, None])[:, 0]
    torch.testing.assert_close(back, pixel)


def test_pose_is_the_offset_rotation():
    v = torch.randn(3, 100, 3)
    R = torch.linalg.qr(torch.randn(3, 3, 3))[0]
    offset = torch.tensor(MESH_OFFSET)
    assert torch.equal(pose(v, R), (v + offset) @ R.transpose(-1, -2))
    assert torch.equal(pose(v, None), v + offset)
    v64, R64 = v[0].double(), R[0].double()
    assert torch.equal(pose(v64, R64), (v64 + offset.double()) @ R64.T)
    s, t = torch.rand(3, 1), torch.rand(3, 3)
    expected = weak_perspective_to_crop((v + offset) @ R.transpose(-1, -2), s, t, 64)
    assert torch.equal(pose_to_crop(v, R, s, t, 64), expected)


def test_nme_batch_is_the_benchmark_nme():
    g = torch.Generator().manual_seed(0)
    gt = torch.rand(5, 68, 2, generator=g, dtype=torch.float64) * 200
    pred = gt + torch.randn(5, 68, 2, generator=g, dtype=torch.float64) * 3
    bbox = torch.tensor([[10.0, 20.0, 150.0, 180.0]] * 5, dtype=torch.float64)
    bbox[:, 2] += torch.arange(5)
    ref = [nme(gt[b].numpy(), pred[b].numpy(), bbox[b].numpy()) for b in range(5)]
    np.testing.assert_allclose(nme_batch(gt, pred, bbox).numpy(), ref, rtol=1e-12)
    # crop pixels: landmarks and box scaled alike, the same value; and the formula the
    # training validation logged before (mean distance over the scaled normaliser)
    k = torch.rand(5, dtype=torch.float64) + 0.5
    crop_nme = nme_batch(gt * k[:, None, None], pred * k[:, None, None], bbox, scale=k)
    np.testing.assert_allclose(crop_nme.numpy(), ref, rtol=1e-12)
    gt32, pred32 = (x.float() * k.float()[:, None, None] for x in (gt, pred))
    bbox32, k32 = bbox.float(), k.float()
    norm = torch.sqrt(bbox32[:, 2] * bbox32[:, 3]) * k32
    old = ((pred32 - gt32).norm(dim=-1).mean(-1) / norm * 100).mean()
    torch.testing.assert_close(nme_batch(gt32, pred32, bbox32, scale=k32).mean(), old)
