import math

import numpy as np
import pytest
import torch

from dad3dheads.geometry.euler import euler_to_matrix
from dad3dheads.geometry.projection import project_to_image
from dad3dheads.geometry.rotations import rotation_frobenius_error
from dad3dheads.geometry.view import (
    intrinsics_from_projection,
    ray_rotation,
    to_camera_frame,
    to_view_frame,
)
from dad3dheads.synth.compose import projection_matrix

K = torch.tensor([500.0, 520.0, 200.0, 150.0], dtype=torch.float64)


def test_ray_rotation_is_a_rotation_taking_the_axis_onto_the_ray():
    px = torch.tensor([[200.0, 150.0], [20.0, 290.0], [390.0, 5.0]], dtype=torch.float64)
    R = ray_rotation(px, K.expand(3, 4))
    eye = torch.eye(3, dtype=torch.float64)
    assert torch.allclose(R @ R.transpose(-1, -2), eye.expand(3, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(3, dtype=torch.float64))
    assert torch.allclose(R[0], eye, atol=1e-12)  # the principal point: no correction
    d = torch.stack(((px[:, 0] - K[2]) / K[0], (px[:, 1] - K[3]) / K[1], torch.ones(3)), -1)
    d = d / d.norm(dim=-1, keepdim=True)
    assert torch.allclose(R[..., 2], d, atol=1e-12)  # +z goes onto the ray
    # the smallest such rotation: its axis is perpendicular to both, its angle theirs
    angle = torch.arccos(d[:, 2])
    assert torch.allclose(rotation_frobenius_error(R, eye), 2 * math.sqrt(2) * torch.sin(angle / 2))


def test_view_and_camera_frames_are_inverse():
    R = euler_to_matrix(torch.tensor([[0.4, -0.2, 0.1], [-1.2, 0.3, -0.5]], dtype=torch.float64))
    px = torch.tensor([[30.0, 40.0], [300.0, 260.0]], dtype=torch.float64)
    Rv = to_view_frame(R, px, K.expand(2, 4))
    assert torch.allclose(to_camera_frame(Rv, px, K.expand(2, 4)), R, atol=1e-12)
    assert rotation_frobenius_error(Rv, R).min() > 0.05  # off-axis: the frames differ


def test_intrinsics_from_the_dataset_projection_matrix_reproject_exactly():
    H = 384
    P = torch.from_numpy(projection_matrix(610.0, 590.0, 180.0, 205.0, H))
    k = intrinsics_from_projection(P, H)
    assert k.tolist() == pytest.approx([610.0, 590.0, 180.0, 205.0])
    X = torch.tensor([[0.1, -0.05, 0.02], [-0.08, 0.12, -0.03]], dtype=torch.float64)
    MV = torch.eye(4, dtype=torch.float64)
    MV[2, 3] = -1.5  # 1.5 m in front of the graphics camera (looking down -z)
    px, _ = project_to_image(X, MV, P, H)
    # the same points through the pinhole (vision frame: y down, z forward)
    Xv = X * torch.tensor([1.0, -1.0, -1.0]) + torch.tensor([0.0, 0.0, 1.5])
    pin = torch.stack((k[0] * Xv[:, 0] / Xv[:, 2] + k[2], k[1] * Xv[:, 1] / Xv[:, 2] + k[3]), -1)
    assert torch.allclose(px, pin, atol=1e-9)


def test_an_off_axis_head_looks_like_its_view_frame_rotation():
    """What a crop shows: the best weak-perspective fit to the perspective image of
    an off-centre head is its VIEW-frame rotation, not its camera-frame one."""
    rng = np.random.default_rng(0)
    pts = torch.from_numpy(rng.normal(0, 0.08, (400, 3)))  # a head-sized cloud
    R_cam = euler_to_matrix(torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64))
    f, centre = 300.0, torch.tensor([0.35, -0.25, 1.2], dtype=torch.float64)  # ~20 deg off-axis
    k = torch.tensor([f, f, 0.0, 0.0], dtype=torch.float64)
    cam = pts @ R_cam.T + centre
    img = f * cam[:, :2] / cam[:, 2:]
    anchor = f * centre[:2] / centre[2]
    # orthographic fit: img ~ M @ pts + b, rows of M are s * (first two rows of R)
    A = torch.cat((pts, torch.ones(len(pts), 1, dtype=pts.dtype)), 1)
    M = torch.linalg.lstsq(A, img).solution[:3].T
    r1, r2 = M[0] / M[0].norm(), M[1] / M[1].norm()
    r2 = r2 - (r1 @ r2) * r1
    r2 = r2 / r2.norm()
    R_fit = torch.stack((r1, r2, torch.linalg.cross(r1, r2)))
    R_view = to_view_frame(R_cam, anchor, k)
    err_view = float(rotation_frobenius_error(R_fit, R_view))
    err_cam = float(rotation_frobenius_error(R_fit, R_cam))
    assert err_cam > 0.3  # ~20 degrees
    assert err_view < 0.1 * err_cam
