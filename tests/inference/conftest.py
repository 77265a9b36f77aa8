"""A small untrained checkpoint: exercises the inference pipeline, not accuracy."""

import pytest
import torch

from dad3dheads.train import DAD3DLightning, load_config

SMALL = [
    "model.encoder=resnet18",
    "model.image_size=64",
    "model.feature_size=32",
    "model.num_shape=10",
    "model.num_expression=52",
]


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    """An untrained small network saved like a trained one (the pipeline, not accuracy)."""
    torch.manual_seed(0)
    module = DAD3DLightning(load_config(None, SMALL).to_dict())
    path = tmp_path_factory.mktemp("ckpt") / "tiny.ckpt"
    ckpt = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(ckpt)
    torch.save(ckpt, path)
    return path
