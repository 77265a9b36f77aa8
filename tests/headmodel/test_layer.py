import numpy as np
import pytest
import torch
from smplx.lbs import lbs as smplx_lbs

from dad3dheads.headmodel import HeadModelLayer, load_flame_pickle


def smplx_reference(arrays, shape, expr, pose, dtype):
    """smplx's LBS on the raw arrays (the reference). Its Rodrigues adds 1e-8 to each
    axis-angle component, so float64 agreement is ~1e-9 m, not machine precision."""
    S, E = shape.shape[1], expr.shape[1]
    sd = arrays["shapedirs"]
    dirs = np.concatenate([sd[:, :, :S], sd[:, :, 300 : 300 + E]], axis=2)
    posedirs = arrays["posedirs"].reshape(-1, 36).T
    parents = arrays["kintree_table"][0].astype(np.int64)
    parents[0] = -1
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype)  # noqa: E731
    B = shape.shape[0]
    verts, joints = smplx_lbs(
        torch.cat([shape, expr], 1),
        pose,
        t(arrays["v_template"]).expand(B, -1, -1),
        t(dirs),
        t(posedirs),
        t(arrays["J_regressor"].toarray()),
        torch.as_tensor(parents),
        t(arrays["weights"]),
    )
    return verts, joints


def random_params(B, S, E, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s, scale=1.0: (torch.randn(*s, generator=g) * scale).to(dtype)  # noqa: E731
    return dict(
        shape=r(B, S, scale=2.0),
        expression=r(B, E, scale=2.0),
        global_pose=r(B, 3, scale=0.8),
        neck_pose=r(B, 3, scale=0.3),
        jaw_pose=r(B, 3, scale=0.2),
        eye_pose=r(B, 6, scale=0.3),
    )


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-7), (torch.float32, 1e-5)])
@pytest.mark.parametrize("S,E", [(300, 100), (100, 50)])
def test_layer_matches_smplx_lbs(flame_pickle, dtype, tol, S, E):
    path, arrays = flame_pickle
    data = load_flame_pickle(path)
    layer = HeadModelLayer(data, num_shape=S, num_expression=E, dtype=dtype)
    p = random_params(6, S, E, dtype)
    out = layer(**p)
    pose = torch.cat([p["global_pose"], p["neck_pose"], p["jaw_pose"], p["eye_pose"]], 1)
    ref_v, ref_j = smplx_reference(arrays, p["shape"], p["expression"], pose, dtype)
    assert out.vertices.shape == (6, 5023, 3) and out.joints.shape == (6, 5, 3)
    assert (out.vertices - ref_v).abs().max() < tol
    assert (out.joints - ref_j).abs().max() < tol


def test_omitted_parameters_are_zero_and_short_vectors_pad(flame_pickle):
    path, arrays = flame_pickle
    layer = HeadModelLayer(load_flame_pickle(path), dtype=torch.float64)
    out = layer(batch_size=2)
    np.testing.assert_allclose(out.vertices[0].numpy(), arrays["v_template"], atol=1e-12)
    shape = torch.randn(2, 10, dtype=torch.float64)
    full = torch.nn.functional.pad(shape, (0, 290))
    torch.testing.assert_close(layer(shape=shape).vertices, layer(shape=full).vertices)
    with pytest.raises(ValueError, match="at most 300"):
        layer(shape=torch.zeros(2, 301, dtype=torch.float64))
    with pytest.raises(ValueError, match="batch size"):
        layer()
    with pytest.raises(ValueError, match="batch size"):
        layer(shape=torch.zeros(2, 3), jaw_pose=torch.zeros(3, 3))
    with pytest.raises(ValueError, match="jaw_pose"):
        layer(jaw_pose=torch.zeros(2, 4))


def test_layer_is_stateless_differentiable_and_batch_consistent(flame_pickle):
    path, _ = flame_pickle
    layer = HeadModelLayer(load_flame_pickle(path), num_shape=20, num_expression=10)
    assert len(list(layer.parameters())) == 0
    assert {n for n, _ in layer.named_buffers()} >= {"v_template", "blend_dirs", "lbs_weights_t"}
    p = random_params(3, 20, 10, torch.float32, seed=1)
    for v in p.values():
        v.requires_grad_(True)
    out = layer(**p)
    out.vertices.sum().backward()
    assert all(torch.isfinite(v.grad).all() and v.grad.abs().sum() > 0 for v in p.values())
    single = layer(**{k: v[1:2].detach() for k, v in p.items()})
    torch.testing.assert_close(single.vertices[0], out.vertices[1].detach(), atol=1e-6, rtol=0)
    layer64 = layer.double()
    assert layer64.blend_dirs.dtype == torch.float64
