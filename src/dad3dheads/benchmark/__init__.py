"""The DAD-3DHeads benchmark: metrics exactly as published, fast, with readable reports."""

from .io import (
    GroundTruth,
    Prediction,
    SubmissionError,
    load_ground_truth,
    load_submission,
    save_ground_truth_npz,
    save_submission_npz,
    validate_prediction,
)
from .metrics import chamfer, nme, pose_angle_deg, pose_error, zn_accuracy
from .score import BenchmarkResult, Topology, make_ground_truth, score, score_sample

__all__ = [
    "BenchmarkResult",
    "GroundTruth",
    "Prediction",
    "SubmissionError",
    "Topology",
    "chamfer",
    "load_ground_truth",
    "load_submission",
    "make_ground_truth",
    "nme",
    "pose_angle_deg",
    "pose_error",
    "save_ground_truth_npz",
    "save_submission_npz",
    "score",
    "score_sample",
    "validate_prediction",
    "zn_accuracy",
]
