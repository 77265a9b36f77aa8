"""Synthetic DAD-3DHeads-format datasets: scene sampling, rendering, attributes."""

from .compose import ComposeResult, HeadModelBundle, compose, projection_matrix
from .generate import SynthConfig, make_bundle, model_info, synthesize
from .scene import Scene, pose_category, sample_scene

__all__ = [
    "ComposeResult",
    "HeadModelBundle",
    "Scene",
    "SynthConfig",
    "compose",
    "make_bundle",
    "model_info",
    "pose_category",
    "projection_matrix",
    "sample_scene",
    "synthesize",
]
