"""Inference on real images: face detection, head crops, DAD-3DNet, outputs in image pixels."""

from .default_model import (
    DEFAULT_MODEL_LABEL,
    MODELS,
    SYNTHETIC_MODEL_LABEL,
    default_checkpoint,
    model_checkpoint,
    resolve_checkpoint,
)
from .detector import Detection, FaceDetector, RetinaFaceDetector, face_to_head_box
from .predictor import HeadPrediction, ImagePrediction, Predictor

__all__ = [
    "DEFAULT_MODEL_LABEL",
    "MODELS",
    "SYNTHETIC_MODEL_LABEL",
    "Detection",
    "FaceDetector",
    "HeadPrediction",
    "ImagePrediction",
    "Predictor",
    "RetinaFaceDetector",
    "default_checkpoint",
    "face_to_head_box",
    "model_checkpoint",
    "resolve_checkpoint",
]
