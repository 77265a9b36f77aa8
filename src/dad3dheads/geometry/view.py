"""Camera-frame head rotation from what a crop shows: the viewing-ray correction.

A network that sees only a head crop sees the head relative to its VIEWING
RAY, the line from the camera centre through the head. The benchmark's
rotation is relative to the camera's optical axis. For a head away from the
image centre the two differ by the rotation that turns the optical axis onto
the ray: on the synthetic test split about 5 degrees on average (a pose
error of 0.10-0.13, ``tools/pose_floor.py``), which no crop-only model can
learn. So, as in CLIFF (Li et al., ECCV 2022) and virtual-camera crops, the
network predicts the head's rotation in the ray's frame, ``R_view``, and::

    R_camera = R_ray(anchor pixel, intrinsics) @ R_view

``R_ray`` is the smallest rotation taking the optical axis (+z of the vision
camera) onto the ray through the anchor pixel; the anchor is the image of
the head's rotation centre. All rotations are vision-frame (x right, y down,
z forward), pixels are image pixels with y down.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .rotations import _check_last, _skew

__all__ = ["intrinsics_from_projection", "ray_rotation", "to_camera_frame", "to_view_frame"]


def intrinsics_from_projection(projection: Tensor, image_height: Tensor | float) -> Tensor:
    """``(fx, fy, cx, cy)`` in y-down image pixels from the dataset's ``P`` ``(*, 4, 4)``.

    With ``x = c0 / c3`` and ``y = H - c1 / c3`` (``docs/conventions.md`` §2)
    and ``c3 = -z``: ``fx = P00``, ``cx = -P02``, ``fy = P11``,
    ``cy = H + P12`` (``docs/conventions.md`` §11).
    """
    _check_last(projection, (4, 4), "projection")
    H = torch.as_tensor(image_height, dtype=projection.dtype, device=projection.device)
    return torch.stack(
        (
            projection[..., 0, 0],
            projection[..., 1, 1],
            -projection[..., 0, 2],
            H + projection[..., 1, 2],
        ),
        dim=-1,
    )


def ray_rotation(pixels: Tensor, intrinsics: Tensor) -> Tensor:
    """The smallest rotation taking +z onto the ray through ``pixels``.

    Args:
        pixels: ``(*, 2)`` image pixels (y down).
        intrinsics: ``(*, 4)`` ``(fx, fy, cx, cy)``.

    Returns:
        ``(*, 3, 3)`` vision-frame rotations (the identity at the principal point).
    """
    _check_last(pixels, (2,), "pixels")
    _check_last(intrinsics, (4,), "intrinsics")
    fx, fy, cx, cy = intrinsics.unbind(-1)
    d = torch.stack(
        ((pixels[..., 0] - cx) / fx, (pixels[..., 1] - cy) / fy, torch.ones_like(fx)), dim=-1
    )
    d = d / d.norm(dim=-1, keepdim=True)
    # Rodrigues for z -> d: v = z x d = (-dy, dx, 0), c = z . d = dz > 0
    v = torch.stack((-d[..., 1], d[..., 0], torch.zeros_like(fx)), dim=-1)
    K = _skew(v)
    c = d[..., 2]
    eye = torch.eye(3, dtype=d.dtype, device=d.device).expand(K.shape)
    return eye + K + (K @ K) / (1.0 + c)[..., None, None]


def to_camera_frame(rotation_view: Tensor, pixels: Tensor, intrinsics: Tensor) -> Tensor:
    """``R_camera = R_ray @ R_view`` (``(*, 3, 3)``)."""
    return ray_rotation(pixels, intrinsics).to(rotation_view.dtype) @ rotation_view


def to_view_frame(rotation_camera: Tensor, pixels: Tensor, intrinsics: Tensor) -> Tensor:
    """``R_view = R_ray^T @ R_camera`` (``(*, 3, 3)``), the inverse of :func:`to_camera_frame`."""
    return ray_rotation(pixels, intrinsics).to(rotation_camera.dtype).transpose(-1, -2) @ (
        rotation_camera
    )
