import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dad3dheads.geometry import (
    CropBox,
    CropTransform,
    extend_bbox,
    head_crop_transform,
    model_to_graphics_camera,
    model_view_to_vision_rotation,
    project_to_image,
    similarity_procrustes,
    weak_perspective_to_crop,
)


def perspective_pixels(fx, fy, cx, cy, near=0.01, far=10.0):
    """A projection matrix straight to bottom-left-origin pixels (the dataset's form)."""
    a = -(far + near) / (far - near)
    b = -2 * far * near / (far - near)
    return torch.tensor(
        [[fx, 0, -cx, 0], [0, fy, -cy, 0], [0, 0, a, b], [0, 0, -1, 0]], dtype=torch.float64
    )


def test_project_to_image_pinhole_known_values():
    # camera at the origin looking down -z; a point 1 m in front, 0.1 m right, 0.2 m up
    MV = torch.eye(4)
    H = 480.0
    P = perspective_pixels(500.0, 500.0, 320.0, 240.0)
    v = torch.tensor([[0.1, 0.2, -1.0], [0.0, 0.0, -2.0]])
    px, w = project_to_image(v, MV, P, H)
    # x = fx * X / depth + cx; y_up = fy * Y / depth + cy; y_down = H - y_up
    torch.testing.assert_close(px[0], torch.tensor([320 + 50.0, H - (240 + 100.0)]))
    torch.testing.assert_close(px[1], torch.tensor([320.0, H - 240.0]))
    torch.testing.assert_close(w, torch.tensor([1.0, 2.0]))


def test_project_batched_matches_loop():
    g = torch.Generator().manual_seed(0)
    B, N = 4, 10
    v = torch.randn(B, N, 3, generator=g) * 0.1
    R = torch.from_numpy(Rotation.random(B, random_state=1).as_matrix())
    MV = torch.eye(4).repeat(B, 1, 1)
    MV[:, :3, :3] = R
    MV[:, 2, 3] = -1.5
    P = perspective_pixels(600, 600, 200, 150).expand(B, 4, 4)
    H = torch.tensor([300.0, 310.0, 320.0, 330.0])
    px, _ = project_to_image(v, MV, P, H)
    for b in range(B):
        for i in range(N):
            c = P[b] @ MV[b] @ torch.cat([v[b, i], torch.ones(1)])
            want = torch.stack([c[0] / c[3], H[b] - c[1] / c[3]])
            torch.testing.assert_close(px[b, i], want)
    cam = model_to_graphics_camera(v, MV)
    torch.testing.assert_close(cam, v @ R.transpose(-1, -2) + MV[:, None, :3, 3])


def test_vision_rotation_of_frontal_model_view():
    MV = torch.eye(4)
    R = model_view_to_vision_rotation(MV)
    torch.testing.assert_close(R, torch.diag(torch.tensor([1.0, -1.0, -1.0])))


def test_weak_perspective_known_values():
    pts = torch.tensor([[[-1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.5]]])
    out = weak_perspective_to_crop(pts, torch.zeros(1, 1), torch.zeros(1, 3), 256)
    torch.testing.assert_close(
        out[0, :, :2], torch.tensor([[0.0, 0.0], [256.0, 256.0], [128.0, 128.0]])
    )
    out = weak_perspective_to_crop(pts, torch.tensor([[1.0]]), torch.tensor([[0.5, -0.5]]), 100)
    # ((p * 2) + t + 1) / 2 * 100
    torch.testing.assert_close(out[0, 2, :2], torch.tensor([75.0, 25.0]))
    with pytest.raises(ValueError, match="translation"):
        weak_perspective_to_crop(pts, torch.zeros(1, 1), torch.zeros(1, 4), 100)


@pytest.mark.parametrize("allow_reflection", [False, True])
def test_procrustes_recovers_similarity(allow_reflection):
    g = torch.Generator().manual_seed(3)
    src = torch.randn(5, 7, 3, generator=g)
    R = torch.from_numpy(Rotation.random(5, random_state=2).as_matrix())
    s = torch.tensor([0.5, 1.0, 2.0, 3.0, 10.0])
    t = torch.randn(5, 3, generator=g)
    tgt = s[:, None, None] * src @ R + t[:, None, :]
    fit = similarity_procrustes(src, tgt, allow_reflection=allow_reflection)
    torch.testing.assert_close(fit.scale, s)
    torch.testing.assert_close(fit.rotation, R)
    torch.testing.assert_close(fit.translation, t)
    torch.testing.assert_close(fit.apply(src), tgt)


def test_procrustes_reflection_option():
    g = torch.Generator().manual_seed(4)
    src = torch.randn(20, 3, generator=g)
    mirror = torch.diag(torch.tensor([-1.0, 1.0, 1.0]))
    tgt = 2.0 * src @ mirror + 1.0
    best = similarity_procrustes(src, tgt, allow_reflection=True)
    torch.testing.assert_close(best.apply(src), tgt)
    assert torch.linalg.det(best.rotation) < 0
    proper = similarity_procrustes(src, tgt, allow_reflection=False)
    assert torch.linalg.det(proper.rotation) > 0
    err_best = (best.apply(src) - tgt).square().sum()
    err_proper = (proper.apply(src) - tgt).square().sum()
    assert err_best < 1e-20 < err_proper


def test_procrustes_matches_matlab_style_reference():
    """Against an independent implementation of the classic MATLAB-port procrustes."""

    def reference(X, Y):  # target X, source Y; returns (b, T, c) with Z = b Y T + c
        muX, muY = X.mean(0), Y.mean(0)
        X0, Y0 = X - muX, Y - muY
        normX, normY = np.sqrt((X0**2).sum()), np.sqrt((Y0**2).sum())
        X0, Y0 = X0 / normX, Y0 / normY
        U, s, Vt = np.linalg.svd(X0.T @ Y0)
        T = Vt.T @ U.T
        b = s.sum() * normX / normY
        return b, T, muX - b * muY @ T

    rng = np.random.default_rng(5)
    for _ in range(10):
        X, Y = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
        b, T, c = reference(X, Y)
        fit = similarity_procrustes(torch.from_numpy(Y), torch.from_numpy(X), allow_reflection=True)
        assert abs(fit.scale.item() - b) < 1e-10
        np.testing.assert_allclose(fit.rotation.numpy(), T, atol=1e-10)
        np.testing.assert_allclose(fit.translation.numpy(), c, atol=1e-10)


def test_procrustes_bad_input():
    with pytest.raises(ValueError, match="same shape"):
        similarity_procrustes(torch.zeros(5, 3), torch.zeros(4, 3))
    with pytest.raises(ValueError, match="at least 3"):
        similarity_procrustes(torch.zeros(2, 3), torch.zeros(2, 3))


def test_crop_transform_inverse_and_compose():
    T = CropTransform(origin=(10.5, 20.25), scale=0.37, pad=(3.0, 0.0), out_size=(64, 64))
    p = torch.rand(100, 2) * 500
    torch.testing.assert_close(T.invert(T.apply(p)), p)
    torch.testing.assert_close(T.inverse().apply(T.apply(p)), p)
    U = CropTransform(origin=(1.0, 2.0), scale=2.0, pad=(5.0, 6.0))
    torch.testing.assert_close(T.then(U).apply(p), U.apply(T.apply(p)))
    hom = torch.cat([p, torch.ones(100, 1)], 1) @ T.matrix().T
    torch.testing.assert_close(hom[:, :2], T.apply(p))
    p3 = torch.rand(10, 3)
    torch.testing.assert_close(T.apply(p3)[:, 2], p3[:, 2] * 0.37)
    with pytest.raises(ValueError, match="scale"):
        CropTransform(origin=(0, 0), scale=0.0)


def test_head_crop_transform_maps_box_to_centred_square():
    box = CropBox(100, 50, 300, 150)  # 200 x 100
    T = head_crop_transform(box, 256)
    assert T.scale == pytest.approx(256 / 200)
    corners = torch.tensor([[100.0, 50.0], [300.0, 150.0]])
    # longest side fills the crop; the short side is centred: (256 - 128) / 2 = 64
    torch.testing.assert_close(T.apply(corners), torch.tensor([[0.0, 64.0], [256.0, 192.0]]))
    # resizing is a pure scale in corner-origin pixels: the box centre maps to the crop centre
    torch.testing.assert_close(
        T.apply(torch.tensor([[200.0, 100.0]])), torch.tensor([[128.0, 128.0]])
    )


def test_extend_bbox_clamps_and_rejects():
    box = extend_bbox((10, 10, 100, 50), (0.1, 0.1, 0.1, 0.1), (1000, 1000))
    assert (box.x0, box.y0, box.x1, box.y1) == (0, 5, 120, 65)
    box = extend_bbox((900, 900, 200, 200), (0.05,) * 4, (1000, 950))
    assert (box.x1, box.y1) == (1000, 950)
    with pytest.raises(ValueError, match="does not overlap"):
        extend_bbox((2000, 2000, 10, 10), (0, 0, 0, 0), (100, 100))
    with pytest.raises(ValueError, match="w, h > 0"):
        extend_bbox((0, 0, -1, 10), (0, 0, 0, 0), (100, 100))
    with pytest.raises(ValueError, match="finite"):
        extend_bbox((0, math.nan, 1, 10), (0, 0, 0, 0), (100, 100))
