"""Pure, batched geometry in torch: rotations, Euler conventions, projections,
Procrustes alignment and crop transforms. Frames: ``docs/conventions.md``."""

from .crop import CropBox, CropTransform, extend_bbox, head_crop_transform
from .euler import (
    EULER_CONVENTIONS,
    EulerConvention,
    biwi_matrix_to_euler,
    euler_to_matrix,
    matrix_to_euler,
    matrix_to_tait_bryan,
    tait_bryan_to_matrix,
)
from .procrustes import SimilarityTransform, similarity_procrustes
from .projection import (
    FLIP,
    GRAPHICS_TO_VISION,
    model_to_graphics_camera,
    model_view_to_vision_rotation,
    project_to_image,
    weak_perspective_to_crop,
)
from .rotations import (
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

__all__ = [
    "EULER_CONVENTIONS",
    "FLIP",
    "GRAPHICS_TO_VISION",
    "CropBox",
    "CropTransform",
    "EulerConvention",
    "SimilarityTransform",
    "axis_angle_to_matrix",
    "biwi_matrix_to_euler",
    "euler_to_matrix",
    "extend_bbox",
    "head_crop_transform",
    "matrix_to_axis_angle",
    "matrix_to_euler",
    "matrix_to_quaternion",
    "matrix_to_rotation_6d",
    "matrix_to_tait_bryan",
    "model_to_graphics_camera",
    "model_view_to_vision_rotation",
    "project_to_image",
    "quaternion_to_matrix",
    "rotation_6d_to_matrix",
    "rotation_angle_between",
    "rotation_frobenius_error",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "similarity_procrustes",
    "tait_bryan_to_matrix",
    "weak_perspective_to_crop",
]
