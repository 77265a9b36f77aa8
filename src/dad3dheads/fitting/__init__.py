"""Fitting the head model to image evidence (2D landmarks), in the library, no network needed."""

from .landmarks import (
    INNER_51,
    JAW_17,
    POSE_FIT_SHAPE,
    LandmarkFit,
    LandmarkModel,
    fit_landmarks,
    fitted_rotations,
    landmark_box_size,
)

__all__ = [
    "INNER_51",
    "JAW_17",
    "POSE_FIT_SHAPE",
    "LandmarkFit",
    "LandmarkModel",
    "fit_landmarks",
    "fitted_rotations",
    "landmark_box_size",
]
