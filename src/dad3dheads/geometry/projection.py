"""Projections: the dataset's graphics camera, weak perspective into crops.

Frames (``docs/conventions.md``):

* head-model space: metres, y up, face toward +z (FLAME);
* the dataset's graphics camera: ``MV`` (4x4) maps model space to a camera
  looking down -z with y up; ``P`` (4x4) maps that straight to pixels with a
  BOTTOM-left origin after the perspective divide;
* image pixels: x right, y DOWN, origin at the top-left CORNER of the image
  (the centre of pixel column ``i``, row ``j`` is ``(i + 0.5, j + 0.5)``);
* crop pixels: the same, for the network's square input.

Column vectors throughout: ``c = P @ MV @ [v, 1]``.
"""

from __future__ import annotations

from typing import overload

import numpy as np
import torch
from torch import Tensor

from ..errors import InputError
from .rotations import _check_last

__all__ = [
    "CLIP_FAR",
    "CLIP_NEAR",
    "FLIP",
    "GRAPHICS_TO_VISION",
    "MESH_OFFSET",
    "model_to_graphics_camera",
    "model_view_to_vision_rotation",
    "pinhole_model_view",
    "pinhole_projection",
    "project_to_image",
    "weak_perspective_to_crop",
]

#: ``F = diag(1, -1, -1)`` (float64, read-only): the graphics camera (y up, looking
#: down -z) to the vision camera (y down, looking down +z), and back (``F`` is its own
#: inverse and its own transpose). The one definition of the flip.
FLIP = np.diag([1.0, -1.0, -1.0])
FLIP.setflags(write=False)
#: :data:`FLIP` as a torch tensor (float64; ``.to(x)`` for another dtype or device).
GRAPHICS_TO_VISION = torch.tensor(FLIP)


#: DAD-3DNet's weak-perspective camera rotates ``v + MESH_OFFSET`` (the release's
#: MESH_OFFSET_Z: about the skull centre), so the model-space point
#: ``-MESH_OFFSET`` lands on the crop pixel ``(t + 1) / 2 * S``: the head's anchor.
MESH_OFFSET = (0.0, 0.0, 0.05)


def _homogeneous(points: Tensor) -> Tensor:
    return torch.cat((points, torch.ones_like(points[..., :1])), dim=-1)


def model_to_graphics_camera(vertices: Tensor, model_view: Tensor) -> Tensor:
    """Model-space points into the dataset's graphics camera frame ("MV space").

    Args:
        vertices: ``(*, N, 3)`` model space.
        model_view: ``(*, 4, 4)``.

    Returns:
        ``(*, N, 3)``: ``(MV @ [v, 1])[:3]``; the camera looks down -z, so
        points in front of it have negative z.
    """
    _check_last(vertices, (vertices.shape[-2], 3), "vertices")
    _check_last(model_view, (4, 4), "model_view")
    h = _homogeneous(vertices)
    return (h @ model_view.transpose(-1, -2))[..., :3]


@overload
def project_to_image(
    vertices: Tensor, model_view: Tensor, projection: Tensor, image_height: Tensor | float
) -> tuple[Tensor, Tensor]: ...
@overload
def project_to_image(
    vertices: np.ndarray, model_view: np.ndarray, projection: np.ndarray, image_height: float
) -> tuple[np.ndarray, np.ndarray]: ...
def project_to_image(
    vertices: Tensor | np.ndarray,
    model_view: Tensor | np.ndarray,
    projection: Tensor | np.ndarray,
    image_height: Tensor | float,
) -> tuple[Tensor, Tensor] | tuple[np.ndarray, np.ndarray]:
    """Project model-space vertices to y-down image pixels, as the dataset defines.

    ``c = P @ MV @ [v, 1]``; ``x = c0 / c3``; ``y = H - c1 / c3``.

    Args:
        vertices: ``(*, N, 3)`` model space: a tensor, or a numpy array (then
            ``model_view`` and ``projection`` are numpy too, ``image_height`` a float).
        model_view: ``(*, 4, 4)``.
        projection: ``(*, 4, 4)``.
        image_height: ``H``, the full original image height in pixels: a float
            or a tensor of shape ``(*)``.

    Returns:
        ``(pixels, w)``: ``(*, N, 2)`` pixel coordinates (x right, y down) and
        ``(*, N)`` the homogeneous ``c3`` (for a perspective ``P``, the depth
        in front of the camera).
    """
    if not isinstance(vertices, Tensor):
        v, mv, P = (np.asarray(a) for a in (vertices, model_view, projection))
        if v.shape[-1] != 3 or mv.shape[-2:] != (4, 4) or P.shape[-2:] != (4, 4):
            raise InputError(
                f"vertices, model_view and projection must be (*, N, 3), (*, 4, 4) and "
                f"(*, 4, 4), got {v.shape}, {mv.shape} and {P.shape}"
            )
        hv = np.concatenate([v, np.ones((*v.shape[:-1], 1))], -1)
        c = hv @ np.swapaxes(P @ mv, -1, -2)
        xy = c[..., :2] / c[..., 3:4]
        return np.stack([xy[..., 0], float(image_height) - xy[..., 1]], -1), c[..., 3]
    if not (isinstance(model_view, Tensor) and isinstance(projection, Tensor)):
        raise InputError("model_view and projection must be tensors when vertices are")
    _check_last(projection, (4, 4), "projection")
    _check_last(model_view, (4, 4), "model_view")
    h = _homogeneous(vertices)
    clip = h @ (projection @ model_view).transpose(-1, -2)
    w = clip[..., 3]
    x = clip[..., 0] / w
    y_up = clip[..., 1] / w
    height = torch.as_tensor(image_height, dtype=vertices.dtype, device=vertices.device)
    if height.dim() > 0:
        height = height[..., None]
    return torch.stack((x, height - y_up), dim=-1), w


@overload
def model_view_to_vision_rotation(model_view: Tensor) -> Tensor: ...
@overload
def model_view_to_vision_rotation(model_view: np.ndarray) -> np.ndarray: ...
def model_view_to_vision_rotation(model_view: Tensor | np.ndarray) -> Tensor | np.ndarray:
    """The GT head rotation of the benchmark: ``(diag(1, -1, -1, 1) @ MV)[:3, :3]``,
    that is ``F @ MV[:3, :3]``, in torch or numpy (as given).

    Args:
        model_view: ``(*, 4, 4)``.

    Returns:
        ``(*, 3, 3)``, mapping model space into the vision camera frame. It is
        a rotation only if ``MV``'s upper 3x3 block is (no scale).
    """
    if not isinstance(model_view, Tensor):
        mv = np.asarray(model_view)
        if mv.shape[-2:] != (4, 4):
            raise InputError(f"model_view must be (*, 4, 4), got {mv.shape}")
        return FLIP @ mv[..., :3, :3]
    _check_last(model_view, (4, 4), "model_view")
    flip = GRAPHICS_TO_VISION.to(dtype=model_view.dtype, device=model_view.device)
    return flip @ model_view[..., :3, :3]


def weak_perspective_to_crop(
    points: Tensor, scale: Tensor, translation: Tensor, crop_size: float, *, planar: bool = False
) -> Tensor:
    """DAD-3DNet's weak-perspective camera, into crop pixels.

    ``p = ((points * (1 + scale)) + [tx, ty, 0] + 1) / 2 * crop_size``: points
    already rotated into the vision frame (x right, y down); ``[-1, 1]`` maps
    onto the crop's ``[0, crop_size]``. The z output is the depth in the same
    pixel units (larger is farther).

    Args:
        points: ``(*, N, 3)`` rotated model points (vision frame).
        scale: ``(*, 1)`` (the network's ``s``; the factor is ``1 + s``).
        translation: ``(*, 2)`` or ``(*, 3)`` (only x, y are used).
        crop_size: side of the square crop in pixels.
        planar: ``points`` (and the result) are coordinate planes ``(*, 3, N)``.

    Returns:
        ``(*, N, 3)`` (``planar``: ``(*, 3, N)``): x, y in crop pixels and scaled depth.
    """
    if planar:
        _check_last(points, (3, points.shape[-1]), "points")
    else:
        _check_last(points, (points.shape[-2], 3), "points")
    _check_last(scale, (1,), "scale")
    if translation.shape[-1] not in (2, 3):
        raise InputError(f"translation must be (*, 2) or (*, 3), got {tuple(translation.shape)}")
    t = torch.nn.functional.pad(translation[..., :2], (0, 1))
    # broadcast over the points: one row for every point, or one column for every plane
    if planar:
        t, factor = t[..., :, None], scale[..., :, None]
    else:
        t, factor = t[..., None, :], scale[..., None, :]
    scaled = points * (1.0 + factor) + t
    return (scaled + 1.0) / 2.0 * crop_size


#: the clip planes (metres) written into a pinhole ``P`` (they do not move any pixel)
CLIP_NEAR, CLIP_FAR = 0.01, 10.0


def pinhole_projection(fx: float, fy: float, cx: float, cy: float, height: float) -> np.ndarray:
    """The dataset's ``P`` (4x4, float64) of a pinhole camera with intrinsics
    ``(fx, fy, cx, cy)`` in y-down image pixels (``docs/conventions.md`` §11) for an
    image ``height`` pixels tall: :func:`project_to_image` with it gives
    ``(fx x / z + cx, fy y / z + cy)`` for a vision-frame point ``(x, y, z)``."""
    a = -(CLIP_FAR + CLIP_NEAR) / (CLIP_FAR - CLIP_NEAR)
    b = -2.0 * CLIP_FAR * CLIP_NEAR / (CLIP_FAR - CLIP_NEAR)
    return np.array(
        [
            [fx, 0.0, -cx, 0.0],
            [0.0, fy, -(height - cy), 0.0],
            [0.0, 0.0, a, b],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def pinhole_model_view(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """The dataset's ``MV`` (4x4, float64) of a head placed by a vision-frame rotation
    ``R`` and translation ``t`` (a model point ``v`` goes to ``R v + t``): ``MV`` is
    ``F [R | t]`` with ``F`` the :data:`FLIP` (graphics camera, §2-§3)."""
    mv = np.eye(4)
    mv[:3, :3] = FLIP @ np.asarray(rotation, np.float64)
    mv[:3, 3] = FLIP @ np.asarray(translation, np.float64)
    return mv
