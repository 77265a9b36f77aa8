"""Head-model and asset files must not run code when they are read (issue 24): every
entry point that reads a FLAME pickle, an ``.npz`` head model or one of the authors'
index files refuses a pickle naming a callable, with the file in the message.

The code-running pickles here call ``os.system("touch PWNED")``; each test runs in its
own temporary folder, so the marker appears there if a loader runs the pickle."""

from __future__ import annotations

import os
import pickle
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from dad3dheads.headmodel import (
    HeadAssets,
    HeadModelFileError,
    load_flame_pickle,
    load_head_model,
    load_npz,
)
from dad3dheads.headmodel.safe_pickle import load_npy_pickle, safe_load_pickle


class _System:
    """Unpickling this runs ``touch PWNED`` in the working folder."""

    def __reduce__(self):
        return (os.system, ("touch PWNED",))


@pytest.fixture
def marker(tmp_path, monkeypatch) -> Path:
    monkeypatch.chdir(tmp_path)
    return tmp_path / "PWNED"


def _refused(call, path: Path, marker: Path) -> None:
    with pytest.raises(HeadModelFileError, match=re.escape(str(path))) as info:
        call()
    assert not marker.exists(), f"{path.name}: the loader ran the pickle's code"
    assert info.value.path == path


# ------------------------------------------------------------------ FLAME pickles
@pytest.mark.parametrize("protocol", [0, 2, pickle.HIGHEST_PROTOCOL])
def test_flame_pickle_entry_points_refuse_code(tmp_path, marker, monkeypatch, protocol):
    path = tmp_path / "generic_model.pkl"
    path.write_bytes(pickle.dumps({"v_template": _System()}, protocol=protocol))
    _refused(lambda: load_flame_pickle(path), path, marker)
    _refused(lambda: load_head_model(f"flame:{path}"), path, marker)
    _refused(lambda: load_head_model(path), path, marker)  # a bare .pkl path
    monkeypatch.setenv("DAD3D_FLAME", str(path))
    _refused(lambda: load_head_model("flame"), path, marker)
    _refused(lambda: safe_load_pickle(path), path, marker)


def test_flame_pickle_written_by_torch_save_is_refused(tmp_path, marker):
    path = tmp_path / "flame2023.pkl"
    torch.save({"v_template": _System()}, path)  # a zip archive, not a pickle stream
    _refused(lambda: load_head_model(f"flame:{path}"), path, marker)


def test_npz_head_model_with_a_pickled_object_is_refused(tmp_path, marker):
    path = tmp_path / "head.npz"
    np.savez(path, meta_json=np.array([_System()], dtype=object))
    _refused(lambda: load_npz(path), path, marker)
    _refused(lambda: load_head_model(f"npz:{path}"), path, marker)


# ------------------------------------------------------------------ asset folder
F = 64  # triangles of the stand-in mesh


def _write_assets(root: Path) -> Path:
    """A minimal folder of the authors' index files' layout (stand-in values)."""
    rng = np.random.default_rng(0)
    (root / "flame_indices").mkdir(parents=True)
    torch.save(torch.as_tensor(rng.integers(0, 5023, size=(F, 3))), root / "flame_mesh_faces.pt")
    np.save(root / "head_indices.npy", np.arange(200))
    for name in ("face", "head", "eyeballs", "face_w_ears"):
        np.save(root / "flame_indices" / f"{name}.npy", np.arange(100))
    static = {"lmk_face_idx": np.arange(51) % F, "lmk_b_coords": np.full((51, 3), 1 / 3)}
    (root / "flame_static_embedding.pkl").write_bytes(pickle.dumps(static, protocol=2))
    dynamic = {"lmk_face_idx": np.zeros((3, 17), int), "lmk_b_coords": np.full((3, 17, 3), 1 / 3)}
    np.save(root / "flame_dynamic_embedding.npy", dynamic, allow_pickle=True)
    np.save(root / "indices_2d.npy", np.arange(191))
    for sub in ("keypoints_191", "keypoints_445"):
        (root / "face_keypoints" / sub).mkdir(parents=True)
        regions = {"left": np.arange(5), "right": np.arange(5, 10)}
        np.save(root / "face_keypoints" / sub / "eyes.npy", regions, allow_pickle=True)
    return root


def _evil_npy_index(path: Path) -> None:
    np.save(path, np.array([_System(), 1], dtype=object), allow_pickle=True)


def _evil_npy_dict(path: Path) -> None:
    np.save(path, {"lmk_face_idx": _System()}, allow_pickle=True)


def _evil_pickle(path: Path) -> None:
    path.write_bytes(pickle.dumps({"lmk_face_idx": _System()}, protocol=2))


def _evil_torch(path: Path) -> None:
    torch.save(_System(), path)


#: every file HeadAssets.from_directory reads, and a code-running file of its kind
ASSET_FILES = {
    "flame_mesh_faces.pt": _evil_torch,  # torch.load
    "head_indices.npy": _evil_npy_index,  # .npy, object arrays through the restricted unpickler
    "flame_indices/face.npy": _evil_npy_index,
    "flame_indices/face_w_ears.npy": _evil_npy_index,
    "flame_static_embedding.pkl": _evil_pickle,  # a pickle
    "flame_dynamic_embedding.npy": _evil_npy_dict,  # a pickled dict in a .npy
    "indices_2d.npy": _evil_npy_index,
    "face_keypoints/keypoints_191/eyes.npy": _evil_npy_dict,
    "face_keypoints/keypoints_445/eyes.npy": _evil_npy_dict,
}


def test_stand_in_assets_load(tmp_path):
    """The stand-in folder is valid, so each refusal below is the evil file's."""
    assets = HeadAssets.from_directory(_write_assets(tmp_path / "static"))
    assert len(assets.landmarks_68) == 68 and assets.num_vertices == 5023


@pytest.mark.parametrize("name", sorted(ASSET_FILES))
def test_asset_folder_refuses_a_code_running_file(tmp_path, marker, monkeypatch, name):
    root = _write_assets(tmp_path / "static")
    path = root / name
    ASSET_FILES[name](path)
    _refused(lambda: HeadAssets.from_directory(root), path, marker)
    monkeypatch.setenv("DAD3D_ASSETS", str(root))  # the folder from the environment
    _refused(lambda: HeadAssets.from_directory(), path, marker)


@pytest.mark.parametrize("writer", [_evil_npy_index, _evil_npy_dict])
def test_npy_loader_refuses_code(tmp_path, marker, writer):
    path = tmp_path / "x.npy"
    writer(path)
    _refused(lambda: load_npy_pickle(path), path, marker)


@pytest.mark.assets
def test_real_asset_folder_with_a_code_running_file(tmp_path, marker, assets_dir):
    """The same against a copy of the authors' files (where they are present)."""
    root = tmp_path / "static"
    shutil.copytree(assets_dir, root)
    HeadAssets.from_directory(root)
    for name, writer in ASSET_FILES.items():
        path = root / name
        keep = path.read_bytes()
        writer(path)
        _refused(lambda: HeadAssets.from_directory(root), path, marker)
        path.write_bytes(keep)
