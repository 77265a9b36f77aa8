"""Morphable head models in the FLAME layout: data, loaders, the layer, topology assets."""

from .assets import (
    ALIGNMENT_KEYPOINTS_68,
    ASSETS_ENV,
    HeadAssets,
    LandmarkEmbedding,
    assets_from_model,
    assets_to_extras,
)
from .bounds import SHAPE_SD_LIMIT, CoefficientBounds, coefficient_bounds
from .errors import HeadModelFileError
from .export import save_mesh, save_obj, save_ply
from .layer import HeadModelLayer, HeadModelOutput
from .model import (
    BUILTIN_HEAD_MODELS,
    FLAME_ENV,
    FLAME_JOINT_NAMES,
    HeadModelData,
    content_hash,
    head_model_names,
    load_flame_pickle,
    load_head_model,
    load_npz,
    register_head_model_loader,
    save_npz,
)
from .safe_pickle import UnsafePickleError, load_npy_pickle, safe_load_pickle

__all__ = [
    "ALIGNMENT_KEYPOINTS_68",
    "ASSETS_ENV",
    "BUILTIN_HEAD_MODELS",
    "FLAME_ENV",
    "FLAME_JOINT_NAMES",
    "SHAPE_SD_LIMIT",
    "CoefficientBounds",
    "HeadAssets",
    "HeadModelData",
    "HeadModelFileError",
    "HeadModelLayer",
    "HeadModelOutput",
    "LandmarkEmbedding",
    "UnsafePickleError",
    "assets_from_model",
    "assets_to_extras",
    "coefficient_bounds",
    "content_hash",
    "head_model_names",
    "load_flame_pickle",
    "load_head_model",
    "load_npy_pickle",
    "load_npz",
    "register_head_model_loader",
    "safe_load_pickle",
    "save_mesh",
    "save_npz",
    "save_obj",
    "save_ply",
]
