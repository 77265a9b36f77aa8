"""Posing and skinning a head-model mesh: the one home of each formula.

* :func:`pose_vertices`: the head turned about its rotation centre and placed,
  ``R (v + MESH_OFFSET) + t`` (``docs/conventions.md`` §1, §4, §10; ``R`` a
  vision-frame rotation). The network's decoder, its ONNX graph, the fitters'
  cameras and the dataset's anchor all pose through it.
* :func:`blend_skinning`: linear blend skinning of planar vertices by every
  joint's 3x4 transform (what :class:`~dad3dheads.headmodel.HeadModelLayer` and
  the ONNX graph blend).
* :func:`jaw_skinning`: the same skinning with the jaw the only rotated joint, in
  the split form the fitters evaluate on a few mesh points
  (:mod:`dad3dheads.fitting.points`).

Each takes numpy arrays or torch tensors and returns the same kind, so that one
formula serves the batched torch code and the per-image numpy fits.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch
from torch import Tensor

from ..errors import InputError
from ..geometry.projection import MESH_OFFSET

__all__ = ["blend_skinning", "jaw_skinning", "pose_vertices"]

Array = TypeVar("Array", Tensor, np.ndarray)


def _transpose(m: Array) -> Array:
    return m.transpose(-1, -2) if isinstance(m, Tensor) else np.swapaxes(m, -1, -2)


def pose_vertices(
    vertices: Array,
    rotation: Array | None = None,
    translation: Array | None = None,
    *,
    planar: bool = False,
) -> Array:
    """Model-space points turned by ``rotation`` about the rotation centre and moved by
    ``translation``: ``(v + MESH_OFFSET) R^T + t`` (row vectors).

    Args:
        vertices: ``(*, N, 3)`` or one point ``(3,)``, model space, metres (``planar``:
            ``(*, 3, N)``, all x, then all y, then all z); numpy or torch (the offset
            takes its dtype; a numpy input is added to a float64 offset).
        rotation: ``(*, 3, 3)`` (vision frame), or ``None``: only moved by the offset
            (the head facing the camera, its rotation centre at the origin).
        translation: ``(*, 3)``, the same for every point, or ``None``: no translation.
        planar: ``vertices`` (and the result) are coordinate planes: ``R (v + o) + t``
            column-wise, which onnxruntime evaluates much faster than broadcasting a
            ``(*, 1, 3)`` operand over ``(*, N, 3)``.

    Returns:
        The posed points, in the layout, array type and dtype of ``vertices``.
    """
    axis = -2 if planar else -1
    if vertices.shape[axis] != 3:
        raise InputError(
            f"vertices must be {'(*, 3, N)' if planar else '(*, N, 3)'}, "
            f"got {tuple(vertices.shape)}"
        )
    if isinstance(vertices, Tensor):
        offset = torch.tensor(MESH_OFFSET, dtype=vertices.dtype, device=vertices.device)
    else:
        offset = np.asarray(MESH_OFFSET)
    if planar:
        moved = vertices + offset[:, None]
        posed = moved if rotation is None else rotation @ moved
        return posed if translation is None else posed + translation[..., :, None]
    moved = vertices + offset
    posed = moved if rotation is None else moved @ _transpose(rotation)
    if translation is None:
        return posed
    return posed + (translation if vertices.ndim == 1 else translation[..., None, :])


def blend_skinning(v_posed: Tensor, transforms: Tensor, weights_t: Tensor) -> Tensor:
    """Linear blend skinning on coordinate planes.

    Args:
        v_posed: ``(B, 3, V)`` the rest-pose vertices with every blendshape applied
            (planar).
        transforms: ``(B, 12, J)`` the 3x4 rows of every joint's transform relative
            to the rest pose.
        weights_t: ``(J, V)`` the skinning weights, transposed.

    Returns:
        ``(B, 3, V)``: every vertex moved by the weight-blended transform,
        ``T_v = sum_j w_vj A_j``, ``v' = T_v[:, :3] v + T_v[:, 3]``.
    """
    J, V = weights_t.shape
    T = (transforms.reshape(-1, J) @ weights_t).view(-1, 3, 4, V)
    return (T[:, :, :3] * v_posed[:, None]).sum(2) + T[:, :, 3]


def _matvec(m: Array, x: Array) -> Array:
    if isinstance(x, np.ndarray) and x.ndim == 1:
        return m @ x
    return (m @ x[..., None])[..., 0]


def jaw_skinning(P: Array, Q: Array, omega: Array, joint: Array, jaw_rotation: Array) -> Array:
    """Linear blend skinning with the jaw the only rotated joint, on points split by
    their jaw weight (:mod:`dad3dheads.fitting.points`): a vertex with jaw weight ``a``
    goes to ``(1 - a) v + a (Rj (v - j) + j)``, so a point (a weighted sum of
    vertices) goes to

    ``l = P + Rj Q + omega (I - Rj) j``

    Args:
        P: ``(*, N, 3)`` the points' parts that do not follow the jaw.
        Q: ``(*, N, 3)`` the parts that do (about the model origin).
        omega: ``(*, N, 1)`` the points' jaw weights.
        joint: ``(*, 3)`` the jaw joint.
        jaw_rotation: ``(*, 3, 3)`` ``Rj``.

    Returns:
        ``(*, N, 3)`` model space.
    """
    if isinstance(jaw_rotation, Tensor):
        eye = torch.eye(3, dtype=jaw_rotation.dtype, device=jaw_rotation.device)
    else:
        eye = np.eye(3)
    moved = _matvec(eye - jaw_rotation, joint)  # (*, 3): where the joint's turn moves
    return P + Q @ _transpose(jaw_rotation) + omega * moved[..., None, :]
