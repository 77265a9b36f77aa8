"""The one home of the camera flip, posing and skinning (issue 39): every caller gives
the numbers its own copy of the formula gave. The old formulas are written out here
and compared on random inputs, to the bit where the operations are the same."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dad3dheads.benchmark.metrics import project_points
from dad3dheads.errors import InputError
from dad3dheads.evaluations.biwi import biwi_matrix_to_rotation, rotation_to_biwi_matrix
from dad3dheads.fitting import HeadFit
from dad3dheads.fitting.points import PointBasis, points_with_jacobian
from dad3dheads.geometry import FLIP, GRAPHICS_TO_VISION, model_view_to_vision_rotation
from dad3dheads.geometry.projection import (
    MESH_OFFSET,
    pinhole_model_view,
    pinhole_projection,
    project_to_image,
    weak_perspective_to_crop,
)
from dad3dheads.headmodel import HeadModelLayer, load_head_model
from dad3dheads.headmodel.posing import blend_skinning, jaw_skinning, pose_vertices
from dad3dheads.model.dad3dnet import pose_to_crop

OLD_FLIP = np.diag([1.0, -1.0, -1.0])


def rotations(n: int, seed: int = 0) -> np.ndarray:
    q = np.linalg.qr(np.random.default_rng(seed).normal(size=(n, 3, 3)))[0]
    return q * np.sign(np.linalg.det(q))[:, None, None]  # proper rotations


def test_the_flip_is_one_read_only_constant_in_numpy_and_torch():
    assert np.array_equal(FLIP, OLD_FLIP) and FLIP.dtype == np.float64
    assert torch.equal(GRAPHICS_TO_VISION, torch.from_numpy(OLD_FLIP))
    with pytest.raises(ValueError):
        FLIP[0, 0] = 2.0


def test_vision_rotation_of_a_model_view_in_numpy_is_the_benchmarks_old_formula():
    rng = np.random.default_rng(1)
    mv = np.tile(np.eye(4), (20, 1, 1))
    mv[:, :3, :3] = rotations(20, 1) * rng.uniform(0.5, 2, (20, 1, 1))
    mv[:, :3, 3] = rng.normal(size=(20, 3))
    for m in mv:  # benchmark/metrics.py's gt_rotation before
        old = (np.diag([1.0, -1.0, -1.0, 1.0]) @ m)[:3, :3]
        assert np.array_equal(model_view_to_vision_rotation(m), old)
    torch_r = model_view_to_vision_rotation(torch.from_numpy(mv))
    assert np.array_equal(torch_r.numpy(), model_view_to_vision_rotation(mv))
    with pytest.raises(InputError, match="model_view"):
        model_view_to_vision_rotation(np.eye(3))


def test_flip_callers_give_their_old_numbers():
    R = rotations(10, 2)
    t = np.random.default_rng(2).normal(size=3)
    for r in R:
        mv = pinhole_model_view(r, t)
        assert np.array_equal(mv[:3, :3], OLD_FLIP @ r) and np.array_equal(mv[:3, 3], OLD_FLIP @ t)
        assert np.array_equal(rotation_to_biwi_matrix(r), r @ OLD_FLIP)
        assert np.array_equal(biwi_matrix_to_rotation(r), r @ OLD_FLIP)


def test_pose_vertices_is_the_offset_rotation_in_numpy_and_torch():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(4, 50, 3))
    R, t = rotations(4, 3), rng.normal(size=(4, 3))
    o = np.asarray(MESH_OFFSET)
    for i in range(4):  # the fitters' copies: (v + o) @ R.T + t
        assert np.array_equal(pose_vertices(v[i], R[i], t[i]), (v[i] + o) @ R[i].T + t[i])
        assert np.array_equal(pose_vertices(v[i, 0], R[i]), (v[i, 0] + o) @ R[i].T)
    assert np.array_equal(pose_vertices(v), v + o)
    # HeadFit.model_view's old translation R o + t
    origin = pose_vertices(np.zeros((1, 3)), R[0], t[0])[0]
    assert np.array_equal(origin, R[0] @ o + t[0])
    # torch (the decoder, the landmark fitter), in the vertices' dtype
    for dtype in (torch.float32, torch.float64):
        tv, tR = torch.from_numpy(v).to(dtype), torch.from_numpy(R).to(dtype)
        offset = torch.tensor(MESH_OFFSET, dtype=dtype)
        out = pose_vertices(tv, tR)
        assert out.dtype == dtype
        assert torch.equal(out, (tv + offset) @ tR.transpose(-1, -2))
    with pytest.raises(InputError, match="vertices"):
        pose_vertices(np.zeros((5, 2)))


def test_planar_pose_and_crop_are_the_onnx_graphs_old_formula():
    g = torch.Generator().manual_seed(4)
    B, V, S = 3, 200, 256
    planes = torch.randn(B, 3, V, generator=g)
    R = torch.from_numpy(rotations(B, 4)).float()
    t = torch.randn(B, 2, generator=g) * 0.1
    s = torch.randn(B, 1, generator=g) * 0.1
    # onnx_export.OnnxGraph before: the pose and the crop on coordinate planes
    offset = torch.tensor(MESH_OFFSET, dtype=planes.dtype).view(1, 3, 1)
    factor = 1.0 + s
    shift = torch.nn.functional.pad(t, (0, 1))[:, :, None]
    old = ((R @ (planes + offset)) * factor[:, :, None] + shift + 1.0) / 2.0 * S
    posed = pose_vertices(planes, R, planar=True)
    new = weak_perspective_to_crop(posed, s, t, S, planar=True)
    assert torch.equal(new, old)
    assert torch.equal(pose_to_crop(planes, R, s, t, S, planar=True), old)
    # the same numbers as the row layout (to float precision: another product order)
    rows = weak_perspective_to_crop(pose_vertices(planes.transpose(1, 2), R), s, t, S)
    torch.testing.assert_close(new.transpose(1, 2), rows)
    tr = torch.randn(B, 3, generator=g)
    torch.testing.assert_close(
        pose_vertices(planes, R, tr, planar=True).transpose(1, 2),
        pose_vertices(planes.transpose(1, 2), R, tr),
    )


@pytest.fixture(scope="module")
def layer():
    return HeadModelLayer(load_head_model("open"), num_shape=20, num_expression=10)


def test_blend_skinning_is_the_layers_and_the_onnx_graphs_old_blend(layer):
    g = torch.Generator().manual_seed(5)
    B, J, V = 20, layer.num_joints, layer.num_vertices  # two of the layer's chunks
    coeffs = torch.randn(B, 30, generator=g)
    pose = torch.randn(B, J, 3, generator=g) * 0.3
    v_posed, A, _ = layer.posed_and_transforms(coeffs, pose)
    # onnx_export._skin and HeadModelLayer.forward_full_pose before
    T = (A.reshape(-1, J) @ layer.lbs_weights_t).view(B, 3, 4, V)
    old = (T[:, :, :3] * v_posed[:, None]).sum(2) + T[:, :, 3]
    assert torch.equal(blend_skinning(v_posed, A, layer.lbs_weights_t), old)
    assert torch.equal(layer.skin_planes(coeffs, pose), old)
    verts = v_posed.new_empty(B, V, 3)  # forward_full_pose before: in chunks of the batch
    for start in range(0, B, layer.SKIN_CHUNK):
        stop = min(start + layer.SKIN_CHUNK, B)
        T = (A[start:stop].reshape(-1, J) @ layer.lbs_weights_t).view(-1, 3, 4, V)
        v = v_posed[start:stop, None]
        verts[start:stop] = ((T[:, :, :3] * v).sum(2) + T[:, :, 3]).transpose(1, 2)
    assert torch.equal(layer.forward_full_pose(coeffs, pose).vertices, verts)


def test_jaw_skinning_is_the_fitters_old_formulas():
    rng = np.random.default_rng(6)
    P, Q = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    omega, j = rng.uniform(size=(40, 1)), rng.normal(size=3)
    Rj = rotations(1, 6)[0]
    eye = np.eye(3)
    # MeshPoints.evaluate before (numpy, one sample)
    assert np.array_equal(jaw_skinning(P, Q, omega, j, Rj), P + Q @ Rj.T + omega * ((eye - Rj) @ j))
    # points_with_jacobian and LandmarkModel.forward before (torch, batched)
    tP, tQ = torch.randn(4, 40, 3, dtype=torch.float64), torch.randn(4, 40, 3, dtype=torch.float64)
    tj = torch.randn(4, 3, dtype=torch.float64)
    tR = torch.from_numpy(rotations(4, 7))
    tw = torch.rand(40, dtype=torch.float64)[None, :, None]
    teye = torch.eye(3, dtype=torch.float64)
    old = tP + tQ @ tR.transpose(1, 2) + tw * ((teye - tR) @ tj[..., None])[:, None, :, 0]
    assert torch.equal(jaw_skinning(tP, tQ, tw, tj, tR), old)


def test_jaw_skinning_of_mesh_points_is_the_layers_skinning():
    data = load_head_model("open")
    layer = HeadModelLayer(data, num_shape=10, num_expression=5, dtype=torch.float64)
    basis = PointBasis(layer)
    corners = np.arange(0, data.num_vertices, 97)[:, None].repeat(3, 1)
    ps = basis.at(corners, np.tile([1.0, 0.0, 0.0], (len(corners), 1)))
    c = torch.randn(2, 15, dtype=torch.float64)
    jaw = torch.tensor([0.0, 0.3], dtype=torch.float64)
    points, _, _ = points_with_jacobian(ps, c, jaw)
    pose = torch.zeros(2, 5, 3, dtype=torch.float64)
    pose[:, 2, 0] = jaw
    full = layer.forward_full_pose(c, pose).vertices[:, corners[:, 0]]
    torch.testing.assert_close(points, full)


def test_head_fit_camera_gives_its_old_numbers():
    R, rng = rotations(1, 8)[0], np.random.default_rng(8)
    fit = HeadFit(
        width=640,
        height=480,
        rotation=R,
        translation=np.array([0.01, -0.02, 0.6]),
        focal=700.0,
        shape=np.zeros(3),
        expression=np.zeros(2),
    )
    o = np.asarray(MESH_OFFSET, np.float64)
    old_mv = pinhole_model_view(R, R @ o + fit.translation)
    assert np.array_equal(fit.model_view(), old_mv)
    pts = rng.normal(size=(30, 3)) * 0.1
    X = (pts + o) @ R.T + fit.translation
    old_px = np.stack([700.0 * X[:, 0] / X[:, 2] + 320, 700.0 * X[:, 1] / X[:, 2] + 240], 1)
    px, z = fit.project(pts)
    assert np.array_equal(px, old_px) and np.array_equal(z, X[:, 2])


def test_numpy_projection_is_the_benchmarks_old_formula_and_the_torch_one():
    rng = np.random.default_rng(10)
    R = rotations(1, 10)[0]
    mv = pinhole_model_view(R, np.array([0.02, -0.01, 0.7]))
    P = pinhole_projection(800.0, 810.0, 330.0, 250.0, 480.0)
    pts = rng.normal(size=(40, 3)) * 0.1
    # benchmark/metrics.py's project_points before
    h = np.concatenate([pts, np.ones((len(pts), 1))], 1)
    c = h @ (P @ mv).T
    xy = c[:, :2] / c[:, 3:4]
    old = np.stack([xy[:, 0], 480.0 - xy[:, 1]], 1)
    px, w = project_to_image(pts, mv, P, 480.0)
    assert np.array_equal(px, old) and np.array_equal(w, c[:, 3])
    assert np.array_equal(project_points(pts, mv, P, 480.0), old)
    tpx, tw = project_to_image(*(torch.from_numpy(a) for a in (pts, mv, P)), 480.0)
    np.testing.assert_allclose(tw.numpy(), w, rtol=1e-12)
    np.testing.assert_allclose(tpx.numpy(), px, rtol=1e-12)
    with pytest.raises(InputError, match="model_view"):
        project_to_image(pts, mv[:3], P, 480.0)
