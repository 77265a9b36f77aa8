import pickle

import numpy as np
import pytest
import torch

from dad3dheads.headmodel import (
    ALIGNMENT_KEYPOINTS_68,
    HeadAssets,
    HeadModelFileError,
    assets_from_model,
    assets_to_extras,
    save_obj,
    save_ply,
)


@pytest.mark.assets
def test_68_landmarks_equal_naive_loop_over_raw_files(assets_dir):
    assets = HeadAssets.from_directory(assets_dir)
    # naive reference straight from the raw files
    faces = torch.load(assets_dir / "flame_mesh_faces.pt", weights_only=True).numpy()
    with open(assets_dir / "flame_static_embedding.pkl", "rb") as f:
        static = pickle.load(f, encoding="latin1")
    dynamic = np.load(
        assets_dir / "flame_dynamic_embedding.npy", allow_pickle=True, encoding="latin1"
    ).item()
    rng = np.random.default_rng(0)
    verts = rng.normal(size=(2, 5023, 3))
    want = np.zeros((2, 68, 3))
    for b in range(2):
        for i in range(68):
            if i < 17:
                tri, bc = dynamic["lmk_face_idx"][0][i], dynamic["lmk_b_coords"][0][i]
            else:
                tri, bc = static["lmk_face_idx"][i - 17], static["lmk_b_coords"][i - 17]
            for k in range(3):
                want[b, i] += bc[k] * verts[b, faces[tri][k]]
    got = assets.landmarks68(torch.from_numpy(verts)).numpy()
    np.testing.assert_allclose(got, want, atol=1e-12)
    kp7 = assets.keypoints7(torch.from_numpy(verts)).numpy()
    np.testing.assert_allclose(kp7, want[:, list(ALIGNMENT_KEYPOINTS_68)], atol=1e-12)


@pytest.mark.assets
def test_vertex_sets_and_keypoints(assets_dir):
    a = HeadAssets.from_directory(assets_dir)
    assert a.vertex_set("head").shape == (3669,)
    assert a.vertex_set("face").shape == (2094,)
    assert a.vertex_set("eyeballs").shape == (1090,)
    assert a.keypoints_191.shape == (191,) and a.keypoints_445.shape == (445,)
    np.testing.assert_array_equal(a.keypoints_191, np.load(assets_dir / "indices_2d.npy"))
    # the 191 regions hold exactly the 191 keypoints
    assert sorted(np.concatenate(list(a.regions_191.values()))) == sorted(a.keypoints_191)
    assert sum(len(v) for k, v in a.regions_445.items() if k.startswith("cheeks/")) == 120
    with pytest.raises(KeyError, match="available"):
        a.vertex_set("nope")
    with pytest.raises(ValueError, match="5023-vertex"):
        a.landmarks68(torch.zeros(1, 100, 3))


@pytest.mark.assets
def test_missing_or_bad_asset_files_name_the_file(tmp_path, monkeypatch, assets_dir):
    monkeypatch.delenv("DAD3D_ASSETS", raising=False)
    with pytest.raises(HeadModelFileError, match="DAD3D_ASSETS is not set"):
        HeadAssets.from_directory()
    with pytest.raises(HeadModelFileError, match="asset directory not found"):
        HeadAssets.from_directory(tmp_path / "none")
    import shutil

    copy = tmp_path / "static"
    shutil.copytree(assets_dir, copy)
    (copy / "flame_static_embedding.pkl").unlink()
    with pytest.raises(HeadModelFileError, match=r"flame_static_embedding\.pkl: missing"):
        HeadAssets.from_directory(copy)
    shutil.copy(assets_dir / "flame_static_embedding.pkl", copy)
    np.save(copy / "head_indices.npy", np.array([0, 99999]))
    with pytest.raises(
        HeadModelFileError, match=r"head_indices\.npy: indices must lie in 0\.\.5022"
    ):
        HeadAssets.from_directory(copy)


@pytest.mark.assets
def test_assets_round_trip_through_model_extras(assets_dir, flame_pickle):
    from dataclasses import replace

    from dad3dheads.headmodel import load_flame_pickle

    a = HeadAssets.from_directory(assets_dir)
    data = replace(load_flame_pickle(flame_pickle[0]), extras=assets_to_extras(a))
    b = assets_from_model(data)
    v = torch.randn(1, 5023, 3, dtype=torch.float64)
    torch.testing.assert_close(a.landmarks68(v), b.landmarks68(v))
    np.testing.assert_array_equal(b.keypoints_445, a.keypoints_445)
    with pytest.raises(HeadModelFileError, match="no landmark embedding"):
        assets_from_model(replace(data, extras={}))


def test_obj_and_ply_export(tmp_path):
    v = np.array([[0.123456789, -1.0, 2.5], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2]])
    save_obj(tmp_path / "m.obj", v, f)
    lines = (tmp_path / "m.obj").read_text().splitlines()
    assert "v 0.12345679 -1.00000000 2.50000000" in lines
    assert "f 1 2 3" in lines
    save_obj(tmp_path / "c.obj", v, f, colors=np.array([[255, 0, 0]] * 3))
    assert (
        "v 1.00000000 0.00000000 0.00000000 1.000000 0.000000 0.000000"
        in (tmp_path / "c.obj").read_text()
    )
    save_ply(tmp_path / "m.ply", v, f, colors=np.ones((3, 3)))
    text = (tmp_path / "m.ply").read_text()
    assert "element vertex 3" in text and "3 0 1 2" in text and "255 255 255" in text
    with pytest.raises(ValueError, match="outside"):
        save_obj(tmp_path / "bad.obj", v, np.array([[0, 1, 3]]))
