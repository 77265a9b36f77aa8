"""The stateless morphable-head layer (FLAME layout, linear blend skinning).

Given identity ``shape``, ``expression`` and per-joint axis-angle poses, the
layer computes (``docs/conventions.md``, "Head-model space"; metres):

1. ``v_shaped = T + S @ shape + E @ expression``
2. joints ``J = J_regressor @ v_shaped``
3. ``v_posed = v_shaped + P @ vec(R_j - I for every non-root joint j)``
4. global joint transforms along the kinematic tree, and linear blend
   skinning of ``v_posed`` with the skinning weights.

This is the same function as smplx's ``lbs`` (the tests compare them), laid
out for speed: the three blendshape products are ONE matrix product, joints
are regressed from precomputed joint blendshapes, and skinning blends 3x4
transforms with one batched product instead of a 4x4 product per vertex.

The layer holds only constants (buffers); every parameter is a forward input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import InputError
from ..geometry.rotations import axis_angle_to_matrix
from .model import HeadModelData
from .posing import blend_skinning

__all__ = ["LAYER_INPUTS", "HeadModelLayer", "HeadModelOutput"]


@dataclass
class HeadModelOutput:
    """Result of :class:`HeadModelLayer`.

    Attributes:
        vertices: ``(B, V, 3)`` posed vertices, model space, metres.
        joints: ``(B, J, 3)`` posed joint locations.
    """

    vertices: Tensor
    joints: Tensor


#: the layer's keyword inputs and their widths per sample (``None``: up to the model's
#: number of shape / expression components; poses are axis-angle, 3 per joint)
LAYER_INPUTS: dict[str, int | None] = {
    "shape": None,
    "expression": None,
    "global_pose": 3,
    "neck_pose": 3,
    "jaw_pose": 3,
    "eye_pose": 6,
}


class HeadModelLayer(nn.Module):
    """Differentiable FLAME-layout head model.

    Args:
        data: the model's arrays (:class:`HeadModelData`).
        num_shape: identity components used (default: all the model has;
            the paper uses 300 for FLAME).
        num_expression: expression components used (default: all; paper 100).
        dtype: floating dtype of the buffers.
    """

    v_template: Tensor  # (3, V), planar
    blend_dirs: Tensor  # (S + E + P, 3V), planar columns
    joint_template: Tensor
    joint_dirs: Tensor
    lbs_weights_t: Tensor  # (J, V)
    parents: Tensor
    faces: Tensor

    #: batch chunk for skinning (keeps each blended-transform block in cache)
    SKIN_CHUNK = 16

    def __init__(
        self,
        data: HeadModelData,
        *,
        num_shape: int | None = None,
        num_expression: int | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        data.validate()
        S = data.num_shape if num_shape is None else int(num_shape)
        E = data.num_expression if num_expression is None else int(num_expression)
        if not 0 <= S <= data.num_shape:
            raise InputError(f"num_shape must be in 0..{data.num_shape} for {data.name}, got {S}")
        if not 0 <= E <= data.num_expression:
            raise InputError(
                f"num_expression must be in 0..{data.num_expression} for {data.name}, got {E}"
            )
        self.name = data.name
        self.num_shape = S
        self.num_expression = E
        self.num_vertices = data.num_vertices
        self.num_joints = data.num_joints
        self.joint_names = tuple(data.joint_names)
        V, J = self.num_vertices, self.num_joints
        P = 9 * (J - 1)
        # (K, 3V) with K = S + E + P, rows: shape | expression | pose correctives.
        # Columns are PLANAR (all x, then all y, then all z) so that skinning
        # below works on contiguous coordinate planes.
        dirs = np.concatenate(
            [data.shapedirs[:, :, :S], data.exprdirs[:, :, :E], data.posedirs], axis=2
        )
        blend = dirs.transpose(1, 0, 2).reshape(3 * V, S + E + P).T
        # joints regressed from the shaped mesh: J = Jreg @ (T + dirs @ c)
        joint_template = data.j_regressor @ data.v_template  # (J, 3)
        joint_dirs = np.einsum("jv,vck->kjc", data.j_regressor, dirs[:, :, : S + E])
        self.register_buffer(
            "v_template", torch.as_tensor(np.ascontiguousarray(data.v_template.T), dtype=dtype)
        )
        self.register_buffer(
            "blend_dirs", torch.as_tensor(np.ascontiguousarray(blend), dtype=dtype)
        )
        self.register_buffer("joint_template", torch.as_tensor(joint_template, dtype=dtype))
        self.register_buffer(
            "joint_dirs", torch.as_tensor(joint_dirs.reshape(S + E, J * 3), dtype=dtype)
        )
        # (J, V): skinning weights, transposed for the planar blend
        self.register_buffer(
            "lbs_weights_t",
            torch.as_tensor(np.ascontiguousarray(data.lbs_weights.T), dtype=dtype),
        )
        self.register_buffer("parents", torch.as_tensor(data.parents, dtype=torch.long))
        self.register_buffer("faces", torch.as_tensor(data.faces, dtype=torch.long))
        self._levels = _tree_levels([int(p) for p in data.parents])

    def extra_repr(self) -> str:
        return (
            f"name={self.name!r}, vertices={self.num_vertices}, joints={self.num_joints}, "
            f"shape={self.num_shape}, expression={self.num_expression}"
        )

    def _param(
        self, value: Tensor | None, width: int, name: str, batch: int, pad: bool = False
    ) -> Tensor:
        dtype, device = self.v_template.dtype, self.v_template.device
        if value is None:
            return torch.zeros(batch, width, dtype=dtype, device=device)
        if value.dim() != 2 or value.shape[0] != batch:
            raise InputError(f"{name} must be (B={batch}, {width}), got {tuple(value.shape)}")
        n = value.shape[1]
        if n == width:
            return value.to(dtype)
        if pad and n < width:
            return torch.nn.functional.pad(value.to(dtype), (0, width - n))
        raise InputError(
            f"{name} must have {'at most ' if pad else ''}{width} columns for {self.name}, got {n}"
        )

    def forward(
        self,
        shape: Tensor | None = None,
        expression: Tensor | None = None,
        global_pose: Tensor | None = None,
        neck_pose: Tensor | None = None,
        jaw_pose: Tensor | None = None,
        eye_pose: Tensor | None = None,
        *,
        batch_size: int | None = None,
    ) -> HeadModelOutput:
        """Evaluate the model. Omitted parameters are zero.

        Args:
            shape: ``(B, <= num_shape)`` identity coefficients (zero-padded).
            expression: ``(B, <= num_expression)`` (zero-padded).
            global_pose, neck_pose, jaw_pose: ``(B, 3)`` axis-angle, radians.
            eye_pose: ``(B, 6)``: left eye then right eye, axis-angle.
            batch_size: ``B``; required when no parameter is given, and must
                agree with the parameters otherwise.

        Returns:
            :class:`HeadModelOutput` with ``(B, V, 3)`` vertices and
            ``(B, J, 3)`` joints.
        """
        given = [
            t
            for t in (shape, expression, global_pose, neck_pose, jaw_pose, eye_pose)
            if t is not None
        ]
        sizes = {int(t.shape[0]) for t in given if t.dim() > 0}
        if batch_size is not None:
            sizes.add(int(batch_size))
        if len(sizes) != 1:
            raise InputError(
                "batch size is ambiguous: pass batch_size when no parameter is given, "
                f"and parameters of one batch size (got sizes {sorted(sizes)})"
            )
        B = sizes.pop()
        J = self.num_joints
        shape = self._param(shape, self.num_shape, "shape", B, pad=True)
        expression = self._param(expression, self.num_expression, "expression", B, pad=True)
        if J == 5:
            pose = torch.cat(
                [
                    self._param(global_pose, 3, "global_pose", B),
                    self._param(neck_pose, 3, "neck_pose", B),
                    self._param(jaw_pose, 3, "jaw_pose", B),
                    self._param(eye_pose, 6, "eye_pose", B),
                ],
                dim=1,
            ).view(B, 5, 3)
        else:
            if any(t is not None for t in (neck_pose, jaw_pose, eye_pose)):
                raise InputError(f"{self.name} has {J} joints: only global_pose is supported")
            pose = torch.zeros(B, J, 3, dtype=shape.dtype, device=shape.device)
            pose[:, 0] = self._param(global_pose, 3, "global_pose", B)
        return self.forward_full_pose(torch.cat([shape, expression], dim=1), pose)

    def posed_and_transforms(
        self, coefficients: Tensor, pose: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Everything of :meth:`forward_full_pose` but the per-vertex blend.

        Returns ``v_posed`` ``(B, 3, V)`` (planar: the template plus shape, expression and
        pose correctives), ``A`` ``(B, 12, J)`` (the 3x4 rows of every joint's skinning
        transform relative to the rest pose) and the posed joints ``(B, J, 3)``.
        """
        B, J, V = pose.shape[0], self.num_joints, self.num_vertices
        rot = axis_angle_to_matrix(pose)  # (B, J, 3, 3)
        eye = torch.eye(3, dtype=rot.dtype, device=rot.device)
        pose_feature = (rot[:, 1:] - eye).reshape(B, -1)
        coeffs = torch.cat([coefficients, pose_feature], dim=1)
        v_posed = (coeffs @ self.blend_dirs).add_(self.v_template.reshape(1, -1))
        v_posed = v_posed.view(B, 3, V)  # planar
        joints = torch.addmm(self.joint_template.reshape(1, -1), coefficients, self.joint_dirs)
        joints = joints.view(B, J, 3)

        # Global transforms along the tree, one depth level at a time (FLAME:
        # root; neck; jaw and both eyes), so every level is one batched product.
        rel = joints.clone()
        rel[:, 1:] = joints[:, 1:] - joints[:, self.parents[1:]]
        R = rot.clone()
        t = rel
        for level, level_parents in self._levels:
            R_parent = R[:, level_parents]
            t = t.clone()
            t[:, level] = (R_parent @ rel[:, level, :, None])[..., 0] + t[:, level_parents]
            R[:, level] = R_parent @ rot[:, level]
        # now R: (B, J, 3, 3) global rotations, t: (B, J, 3) posed joint locations
        # Skinning transforms relative to the rest pose: x -> R x + (t - R j_rest)
        t_rel = t - (R @ joints[..., None])[..., 0]
        # (B, 12, J): the 3x4 rows of every joint's transform
        A = torch.cat([R, t_rel[..., None]], dim=-1).permute(0, 2, 3, 1).reshape(B, 12, J)
        return v_posed, A, t

    def forward_full_pose(self, coefficients: Tensor, pose: Tensor) -> HeadModelOutput:
        """The core: ``coefficients`` ``(B, S + E)`` and ``pose`` ``(B, J, 3)`` axis-angle."""
        B, V = pose.shape[0], self.num_vertices
        v_posed, A, t = self.posed_and_transforms(coefficients, pose)
        # skinned in chunks of the batch (cache-sized pieces of the blended transforms)
        verts = v_posed.new_empty(B, V, 3)
        for start in range(0, B, self.SKIN_CHUNK):
            stop = min(start + self.SKIN_CHUNK, B)
            planes = blend_skinning(v_posed[start:stop], A[start:stop], self.lbs_weights_t)
            verts[start:stop] = planes.transpose(1, 2)
        return HeadModelOutput(vertices=verts, joints=t)

    def skin_planes(self, coefficients: Tensor, pose: Tensor) -> Tensor:
        """:meth:`forward_full_pose`'s vertices with the batch skinned in one piece, as
        planes ``(B, 3, V)`` (all x, then all y, then all z): what a traced graph keeps for
        a batch size it does not know (the chunks are a Python loop over the batch)."""
        v_posed, A, _ = self.posed_and_transforms(coefficients, pose)
        return blend_skinning(v_posed, A, self.lbs_weights_t)


def _tree_levels(parents: list[int]) -> list[tuple[list[int], list[int]]]:
    """Non-root joints grouped by depth: ``[(joints, their parents), ...]``, root first."""
    depth = [0] * len(parents)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    levels = []
    for d in range(1, max(depth, default=0) + 1):
        joints = [j for j in range(len(parents)) if depth[j] == d]
        levels.append((joints, [parents[j] for j in joints]))
    return levels
