import pytest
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


def test_rotation_loss_is_the_benchmark_pose_error_and_trains_a_rotation():
    from dad3dheads.geometry.euler import euler_to_matrix
    from dad3dheads.geometry.rotations import rotation_6d_to_matrix, rotation_frobenius_error
    from dad3dheads.losses import rotation_loss

    g = torch.Generator().manual_seed(3)
    a = euler_to_matrix(torch.rand(6, 3, generator=g, dtype=torch.float64) * 2 - 1)
    b = euler_to_matrix(torch.rand(6, 3, generator=g, dtype=torch.float64) * 2 - 1)
    assert float(rotation_loss(a, b)) == pytest.approx(
        float(rotation_frobenius_error(a, b).mean()), abs=1e-6
    )
    assert float(rotation_loss(a, a)) < 1e-3
    # gradient descent on a 6D parameter reaches the target rotation. The loss is
    # an unsquared norm, so at a fixed learning rate Adam keeps bouncing about
    # the minimum (0.006 to 0.027 between steps 200 and 1,000, by CPU rounding):
    # the rate decays to zero, as a training schedule's does
    p6 = torch.tensor([[1.0, 0, 0, 0, 1, 0]], requires_grad=True)
    opt = torch.optim.Adam([p6], lr=0.05)
    decay = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: 1 - i / 300)
    target = b[:1].float()
    for _ in range(300):
        opt.zero_grad()
        loss = rotation_loss(rotation_6d_to_matrix(p6), target)
        loss.backward()
        opt.step()
        decay.step()
    assert float(rotation_frobenius_error(rotation_6d_to_matrix(p6.detach()), target)) < 0.005


def test_yaw_loss_wraps_and_treats_past_90_as_a_bound():
    import math

    from dad3dheads.losses import yaw_error_deg, yaw_loss

    pred = torch.tensor([0.1, math.pi - 0.05, 1.0, 1.7, -1.0])
    target = torch.tensor([0.3, -math.pi + 0.05, 1.8, 1.8, 1.8])
    beyond = torch.tensor([0, 0, 1, 1, 1])
    err = yaw_error_deg(pred, target, beyond)
    want = [math.degrees(0.2), math.degrees(0.1), math.degrees(math.pi / 2 - 1.0), 0.0]
    torch.testing.assert_close(err[:4], torch.tensor(want), atol=1e-4, rtol=0)
    assert err[4] == pytest.approx(math.degrees(math.pi / 2 + 1.0), abs=1e-4)
    w = torch.tensor([1.0, 0, 0, 0, 0])
    assert yaw_loss(pred, target, beyond, w).item() == pytest.approx(0.2, abs=1e-6)
    assert yaw_loss(pred, target, beyond, torch.zeros(5)).item() == 0.0
