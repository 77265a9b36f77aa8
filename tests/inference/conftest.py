"""A small untrained checkpoint: exercises the inference pipeline, not accuracy."""

import pytest
import torch

from dad3dheads.train import DAD3DLightning, load_config
from tests.helpers import SMALL_MODEL as SMALL


def _save_tiny(tmp_path_factory, overrides, name):
    torch.manual_seed(0)
    module = DAD3DLightning(load_config(None, [*SMALL, *overrides]).to_dict())
    path = tmp_path_factory.mktemp("ckpt") / name
    ckpt = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(ckpt)
    torch.save(ckpt, path)
    return path


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    """An untrained small network saved like a trained one (the pipeline, not accuracy)."""
    return _save_tiny(tmp_path_factory, [], "tiny.ckpt")


@pytest.fixture(scope="session")
def tiny_view_checkpoint(tmp_path_factory):
    """The same with ``model.rotation_frame=view`` (rotation per viewing ray + focal head)."""
    return _save_tiny(tmp_path_factory, ["model.rotation_frame=view"], "tiny_view.ckpt")
