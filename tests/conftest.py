"""Shared fixtures: the authors' index files and a synthetic FLAME-format pickle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.helpers import make_flame_arrays, shared_assets_dir, write_flame_pickle


@pytest.fixture(scope="session")
def assets_dir() -> Path:
    d = shared_assets_dir()
    if d is None:
        pytest.skip(
            "the authors' FLAME index files are absent: set DAD3D_ASSETS or place them at "
            "../shared/assets/dad3dheads-static"
        )
    return d


@pytest.fixture(scope="session")
def flame_faces(assets_dir) -> np.ndarray:
    import torch

    return torch.load(assets_dir / "flame_mesh_faces.pt", weights_only=True).numpy()


@pytest.fixture(scope="session")
def flame_pickle(tmp_path_factory, flame_faces) -> tuple[Path, dict]:
    """A FLAME-format pickle with random bases and the real FLAME triangles."""
    arrays = make_flame_arrays(flame_faces, seed=0)
    path = tmp_path_factory.mktemp("flame") / "generic_model.pkl"
    write_flame_pickle(path, arrays)
    return path, arrays
