import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dad3dheads.geometry import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_quaternion,
    matrix_to_rotation_6d,
    quaternion_to_matrix,
    rotation_6d_to_matrix,
    rotation_angle_between,
    rotation_frobenius_error,
    rotation_x,
    rotation_y,
    rotation_z,
)


def random_rotations(*shape, seed=0):
    rng = np.random.default_rng(seed)
    n = int(np.prod(shape)) if shape else 1
    R = Rotation.random(n, random_state=rng).as_matrix()
    return torch.from_numpy(R).reshape(*shape, 3, 3)


def test_axis_rotations_known_values():
    t = torch.tensor(math.pi / 2)
    e = torch.eye(3)
    # right-handed: Rx maps y to z, Ry maps z to x, Rz maps x to y
    torch.testing.assert_close(rotation_x(t) @ e[1], e[2], atol=1e-15, rtol=0)
    torch.testing.assert_close(rotation_y(t) @ e[2], e[0], atol=1e-15, rtol=0)
    torch.testing.assert_close(rotation_z(t) @ e[0], e[1], atol=1e-15, rtol=0)


def test_6d_round_trip_and_layout():
    R = random_rotations(4, 5)
    d6 = matrix_to_rotation_6d(R)
    assert d6.shape == (4, 5, 6)
    # layout: first two columns
    torch.testing.assert_close(d6[..., :3], R[..., :, 0])
    torch.testing.assert_close(d6[..., 3:], R[..., :, 1])
    torch.testing.assert_close(rotation_6d_to_matrix(d6), R, atol=1e-12, rtol=0)


def test_6d_gram_schmidt_of_arbitrary_vectors():
    g = torch.Generator().manual_seed(1)
    d6 = torch.randn(100, 6, generator=g) * 3
    R = rotation_6d_to_matrix(d6)
    eye = torch.eye(3).expand(100, 3, 3)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(100), atol=1e-12, rtol=0)
    # first column is the normalised first vector, second lies in span(a1, a2)
    a1 = d6[:, :3] / d6[:, :3].norm(dim=-1, keepdim=True)
    torch.testing.assert_close(R[..., 0], a1)
    n = torch.linalg.cross(d6[:, :3], d6[:, 3:])
    assert (R[..., 1] * n).sum(-1).abs().max() < 1e-10
    assert ((R[..., 1] * d6[:, 3:]).sum(-1) > 0).all()


def test_axis_angle_against_scipy_and_round_trip():
    rng = np.random.default_rng(2)
    aa = rng.normal(size=(50, 3))
    aa = aa / np.linalg.norm(aa, axis=-1, keepdims=True) * rng.uniform(0, math.pi, (50, 1))
    R = axis_angle_to_matrix(torch.from_numpy(aa))
    torch.testing.assert_close(R, torch.from_numpy(Rotation.from_rotvec(aa).as_matrix()))
    torch.testing.assert_close(matrix_to_axis_angle(R), torch.from_numpy(aa), atol=1e-10, rtol=0)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, math.pi - 1e-7, math.pi])
def test_axis_angle_edge_angles(angle):
    axis = torch.tensor([0.3, -0.5, 0.8])
    axis = axis / axis.norm()
    aa = axis * angle
    R = axis_angle_to_matrix(aa)
    torch.testing.assert_close(R, torch.from_numpy(Rotation.from_rotvec(aa.numpy()).as_matrix()))
    back = matrix_to_axis_angle(R)
    # at pi, +axis and -axis are the same rotation
    torch.testing.assert_close(axis_angle_to_matrix(back), R, atol=1e-12, rtol=0)
    assert abs(back.norm().item() - angle) < 1e-7


def test_axis_angle_gradient_at_zero_is_finite():
    aa = torch.zeros(2, 3, requires_grad=True)
    axis_angle_to_matrix(aa).sum().backward()
    assert torch.isfinite(aa.grad).all()


def test_gradcheck_6d_and_axis_angle():
    d6 = torch.randn(3, 6, requires_grad=True)
    assert torch.autograd.gradcheck(rotation_6d_to_matrix, (d6,))
    aa = torch.randn(3, 3, requires_grad=True)
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (aa,))


def test_quaternion_round_trip_matches_scipy():
    R = random_rotations(200, seed=3)
    q = matrix_to_quaternion(R)
    q_scipy = Rotation.from_matrix(R.numpy()).as_quat()  # x, y, z, w
    q_scipy = np.concatenate([q_scipy[:, 3:], q_scipy[:, :3]], axis=1)
    q_scipy *= np.sign(q_scipy[:, :1])
    torch.testing.assert_close(q, torch.from_numpy(q_scipy), atol=1e-12, rtol=0)
    torch.testing.assert_close(quaternion_to_matrix(q), R, atol=1e-12, rtol=0)


def test_angle_between_and_frobenius_error():
    R = random_rotations(30, seed=4)
    theta = torch.linspace(0, math.pi, 30)
    axis = torch.nn.functional.normalize(torch.randn(30, 3), dim=-1)
    Q = axis_angle_to_matrix(axis * theta[:, None]) @ R
    torch.testing.assert_close(rotation_angle_between(Q, R), theta, atol=1e-7, rtol=0)
    err = rotation_frobenius_error(Q, R)
    torch.testing.assert_close(err, 2 * math.sqrt(2) * torch.sin(theta / 2).abs())
    assert rotation_frobenius_error(R, R).abs().max() < 1e-12


@pytest.mark.parametrize(
    "fn,bad",
    [
        (rotation_6d_to_matrix, torch.zeros(3, 5)),
        (matrix_to_rotation_6d, torch.zeros(3, 3, 2)),
        (axis_angle_to_matrix, torch.zeros(4)),
        (matrix_to_axis_angle, torch.zeros(2, 3)),
    ],
)
def test_bad_shapes_raise(fn, bad):
    with pytest.raises(ValueError, match="shape"):
        fn(bad)


def test_6d_decoding_equals_release_cross_product_completion():
    # The release completes the frame as b3 = n(b1 x a2), b2 = -(b1 x b3).
    d6 = torch.randn(50, 6)
    b1 = torch.nn.functional.normalize(d6[:, :3], dim=-1)
    b3 = torch.nn.functional.normalize(torch.linalg.cross(b1, d6[:, 3:]), dim=-1)
    b2 = -torch.linalg.cross(b1, b3)
    torch.testing.assert_close(rotation_6d_to_matrix(d6), torch.stack((b1, b2, b3), dim=-1))
