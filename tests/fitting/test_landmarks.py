"""The landmark fitter: its landmark model is the layer's, it recovers known poses, degrades
gracefully with noise, keeps coefficients in range and rejects bad input."""

from __future__ import annotations

import pytest
import torch

from dad3dheads.fitting import LandmarkModel, fit_landmarks, landmark_box_size
from dad3dheads.fitting.landmarks import _project_with_jacobian
from dad3dheads.geometry import euler_to_matrix, rotation_angle_between
from dad3dheads.geometry.projection import MESH_OFFSET
from dad3dheads.headmodel import HeadModelLayer, assets_from_model, load_head_model


@pytest.fixture(scope="module")
def open_model():
    data = load_head_model("open")
    assets = assets_from_model(data)
    return data, assets, LandmarkModel(data, assets, num_shape=30)


def _scene(data, assets, n=24, seed=0, max_yaw=80.0):
    g = torch.Generator().manual_seed(seed)
    dt = torch.float64
    layer = HeadModelLayer(data, num_shape=30, dtype=dt)
    shape = torch.randn(n, 30, generator=g, dtype=dt)
    expr = torch.rand(n, 52, generator=g, dtype=dt) * (torch.rand(n, 52, generator=g) < 0.1)
    jaw = torch.zeros(n, 3, dtype=dt)
    jaw[:, 0] = torch.rand(n, generator=g, dtype=dt) * 0.3
    ang = torch.stack(
        [
            (torch.rand(n, generator=g, dtype=dt) * 2 - 1) * max_yaw,
            torch.randn(n, generator=g, dtype=dt) * 12,
            torch.randn(n, generator=g, dtype=dt) * 8,
        ],
        1,
    )
    R = euler_to_matrix(torch.deg2rad(ang), "dad3d")
    v = layer(shape=shape, expression=expr, jaw_pose=jaw).vertices
    lmk = assets.landmarks68(v)
    offset = torch.tensor(MESH_OFFSET, dtype=dt)
    pts = 1500.0 * ((lmk + offset) @ R.transpose(1, 2))[..., :2] + torch.tensor([160.0, 170.0])
    return shape, expr, jaw, R, lmk, pts


def test_landmark_model_is_the_layer(open_model):
    data, assets, model = open_model
    shape, expr, jaw, _, lmk, _ = _scene(data, assets, n=6)
    assert torch.allclose(model(shape, expr, jaw), lmk, atol=1e-7)


def test_analytic_jacobian_matches_finite_differences(open_model):
    _, _, model = open_model
    g = torch.Generator().manual_seed(1)
    dt = torch.float64
    N, K = 3, model.num_shape + model.num_expression
    R = euler_to_matrix(torch.randn(N, 3, generator=g, dtype=dt) * 0.4, "dad3d")
    log_s, t = torch.full((N,), 7.0, dtype=dt), torch.randn(N, 2, dtype=dt)
    c = torch.rand(N, K, generator=g, dtype=dt) * 0.5
    jaw = torch.full((N,), 0.2, dtype=dt)
    _, J = _project_with_jacobian(model, R, log_s, t, c, jaw)
    eps = 1e-6

    def pix(R_, s_, t_, c_, j_):
        return _project_with_jacobian(model, R_, s_, t_, c_, j_)[0]

    cols = []
    for i in range(3):  # body-frame rotation
        d = torch.zeros(N, 3, dtype=dt)
        d[:, i] = eps
        from dad3dheads.geometry import axis_angle_to_matrix

        cols.append(
            (pix(R @ axis_angle_to_matrix(d), log_s, t, c, jaw) - pix(R, log_s, t, c, jaw)) / eps
        )
    cols.append((pix(R, log_s + eps, t, c, jaw) - pix(R, log_s, t, c, jaw)) / eps)
    for i in range(2):
        d = torch.zeros(N, 2, dtype=dt)
        d[:, i] = eps
        cols.append((pix(R, log_s, t + d, c, jaw) - pix(R, log_s, t, c, jaw)) / eps)
    for k in (0, 5, model.num_shape + 3, K - 1):
        d = torch.zeros(N, K, dtype=dt)
        d[:, k] = eps
        num = (pix(R, log_s, t, c + d, jaw) - pix(R, log_s, t, c, jaw)) / eps
        assert torch.allclose(J[..., 6 + k], num, atol=1e-3, rtol=1e-4), k
    cols.append((pix(R, log_s, t, c, jaw + eps) - pix(R, log_s, t, c, jaw)) / eps)
    for j, num in zip([0, 1, 2, 3, 4, 5, J.shape[-1] - 1], cols, strict=True):
        assert torch.allclose(J[..., j], num, atol=1e-3, rtol=1e-4), j


def test_exact_landmarks_recover_the_pose(open_model):
    data, assets, model = open_model
    _, _, _, R, _, pts = _scene(data, assets)
    fit = fit_landmarks(model, pts, shape_prior=1e-4, expression_prior=1e-4, iterations=60)
    angle = torch.rad2deg(rotation_angle_between(fit.rotation, R))
    assert fit.rms_px.median() < 0.1, fit.rms_px
    assert angle.max() < 1.0, angle
    assert angle.mean() < 0.3


def test_noise_degrades_gracefully_and_coefficients_stay_in_range(open_model):
    data, assets, model = open_model
    _, _, _, R, _, pts = _scene(data, assets, seed=3)
    g = torch.Generator().manual_seed(4)
    errs = []
    for sigma in (1.0, 3.0):
        noisy = pts + torch.randn(pts.shape, generator=g, dtype=pts.dtype) * sigma
        fit = fit_landmarks(model, noisy)
        errs.append(torch.rad2deg(rotation_angle_between(fit.rotation, R)).mean().item())
        b = model.bounds
        assert (fit.expression >= torch.as_tensor(b.expression_low) - 1e-9).all()
        assert (fit.expression <= torch.as_tensor(b.expression_high) + 1e-9).all()
        assert (fit.shape.abs() <= torch.as_tensor(b.shape_high[:30]) + 1e-9).all()
    assert errs[0] < 2.0 and errs[1] < 4.0, errs
    assert errs[1] > errs[0]


def test_weights_mask_points_and_bad_input_is_rejected(open_model):
    data, assets, model = open_model
    _, _, _, R, _, pts = _scene(data, assets, n=4, seed=5)
    corrupted = pts.clone()
    corrupted[:, :17] += 40.0  # a jaw line far off, weighted out
    w = torch.ones(4, 68, dtype=torch.float64)
    w[:, :17] = 0
    masked = fit_landmarks(model, corrupted, w)
    plain = fit_landmarks(model, corrupted)
    err_masked = torch.rad2deg(rotation_angle_between(masked.rotation, R))
    err_plain = torch.rad2deg(rotation_angle_between(plain.rotation, R))
    assert err_masked.mean() < 3.0, err_masked
    assert masked.rms_px.max() < 2.0  # over the 51 points it was given
    assert plain.rms_px.min() > 3.0  # the jaw line it could not fit
    assert (err_plain > err_masked).float().mean() >= 0.75
    with pytest.raises(ValueError, match="68, 2"):
        fit_landmarks(model, pts[:, :60])
    with pytest.raises(ValueError, match="at least 6"):
        fit_landmarks(model, pts, torch.zeros(4, 68))
    bad = pts.clone()
    bad[0, 30] = float("nan")
    with pytest.raises(ValueError, match="finite"):
        fit_landmarks(model, bad)


def test_landmark_box_size():
    pts = torch.tensor([[[0.0, 0.0], [4.0, 9.0], [2.0, 1.0]]], dtype=torch.float64)
    assert landmark_box_size(pts).item() == pytest.approx(6.0)
    w = torch.tensor([[1.0, 0.0, 1.0]])
    assert landmark_box_size(pts, w).item() == pytest.approx(2.0**0.5)
