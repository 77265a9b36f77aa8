import torch

from dad3dheads.losses import (
    awing_loss,
    landmark_loss,
    normalize_to_cube,
    reprojection_loss,
    soft_iou_loss,
    vertices_3d_loss,
)


def test_normalize_to_cube():
    v = torch.randn(2, 50, 3) * torch.tensor([1.0, 3.0, 0.5]) + 4.0
    n = normalize_to_cube(v)
    assert n.amax() <= 1 + 1e-6 and n.amin() >= -1 - 1e-6
    assert torch.allclose(n.amax(dim=(1, 2)), torch.ones(2))
    # invariant to translation and scale
    torch.testing.assert_close(normalize_to_cube(v * 7 - 2), n)


def test_losses_are_zero_at_the_target_and_positive_elsewhere():
    torch.manual_seed(0)
    idx = torch.arange(0, 40, 2)
    v = torch.randn(3, 50, 3)
    assert vertices_3d_loss(v, v, idx) == 0
    assert vertices_3d_loss(v + 0.1 * torch.randn_like(v), v, idx) > 0
    # shape-only: a scaled and shifted copy costs nothing
    assert vertices_3d_loss(2 * v + 1, v, idx) < 1e-10
    p = torch.randint(0, 256, (3, 50, 2)).float()  # integers: p + 1 - p is exactly 1
    assert reprojection_loss(p, p, idx) == 0
    assert reprojection_loss(p + 1.0, p, idx) == 1.0
    assert reprojection_loss(p + 1.0, p, idx, smooth=True) == 0.5


def test_landmark_loss_masks_invisible_points():
    t = torch.rand(2, 68, 2)
    vis = torch.zeros(2, 68, dtype=torch.bool)
    vis[:, :10] = True
    p = t.clone()
    p[:, 10:] += 5.0  # invisible: ignored
    assert landmark_loss(p, t, vis) == 0
    p[:, :10] += 0.1
    torch.testing.assert_close(landmark_loss(p, t, vis), torch.tensor(0.1))


def test_heatmap_losses():
    t = torch.zeros(1, 2, 8, 8)
    t[0, :, 3, 4] = 1.0
    good = torch.where(t > 0, 20.0, -20.0)
    assert soft_iou_loss(good, t) < 1e-6
    assert soft_iou_loss(-good, t) > 0.99
    assert awing_loss(good, t) < 1e-6 < awing_loss(-good, t)
    x = torch.zeros(1, 2, 8, 8, requires_grad=True)
    (awing_loss(x, t) + soft_iou_loss(x, t)).backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
