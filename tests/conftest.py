"""Shared fixtures: the authors' index files and a synthetic FLAME-format pickle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.helpers import make_flame_arrays, open_topology, shared_assets_dir, write_flame_pickle

#: FLAME's vertex and triangle counts (the fake model has the same sizes)
FLAME_VERTICES, FLAME_FACES = 5023, 9976


@pytest.fixture(scope="module")
def topo():
    """The open head model's benchmark topology (:func:`tests.helpers.open_topology`)."""
    return open_topology()


@pytest.fixture(scope="session")
def assets_dir() -> Path:
    d = shared_assets_dir()
    if d is None:
        pytest.skip(
            "the authors' FLAME index files are absent: set DAD3D_ASSETS or place them at "
            "../shared/assets/dad3dheads-static"
        )
    return d


def _real_faces(assets: Path) -> np.ndarray:
    import torch

    return torch.load(assets / "flame_mesh_faces.pt", weights_only=True).numpy()


@pytest.fixture(scope="session")
def flame_faces(assets_dir) -> np.ndarray:
    """The real FLAME triangles (the authors' files), for tests that need FLAME's topology."""
    return _real_faces(assets_dir)


def synthetic_faces(
    num_vertices: int = FLAME_VERTICES, num_faces: int = FLAME_FACES, seed: int = 0
) -> np.ndarray:
    """Valid triangles over ``num_vertices`` vertices: triangle strips along random
    vertex orders (three distinct vertices per face, every vertex used)."""
    rng = np.random.default_rng(seed)
    faces: list[np.ndarray] = []
    while sum(len(f) for f in faces) < num_faces:
        order = rng.permutation(num_vertices)
        faces.append(np.stack([order[:-2], order[1:-1], order[2:]], axis=1))
    return np.concatenate(faces)[:num_faces].astype(np.int64)


@pytest.fixture(scope="session")
def flame_pickle(tmp_path_factory) -> tuple[Path, dict]:
    """A FLAME-format pickle with random bases: the real FLAME triangles where the
    authors' files are present, synthetic ones otherwise.

    Linear blend skinning never reads the triangles, so the tests that compare the
    layer with smplx need none of the authors' files and run in every checkout; the
    real triangles serve the ``assets`` tests that index FLAME's faces (landmark
    embeddings). The bases, weights and joints are the same either way.
    """
    d = shared_assets_dir()
    faces = synthetic_faces() if d is None else _real_faces(d)
    arrays = make_flame_arrays(faces, seed=0)
    path = tmp_path_factory.mktemp("flame") / "generic_model.pkl"
    write_flame_pickle(path, arrays)
    return path, arrays
