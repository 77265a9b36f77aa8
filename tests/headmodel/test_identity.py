"""A head model's identity (``metadata["content_sha256"]``): FLAME pickles get one at
load time, as the open model has from its build, so that a checkpoint trained on one
FLAME file refuses another (model/checkpoint.py ``load_model``)."""

import numpy as np

from dad3dheads.headmodel import load_flame_pickle, load_head_model, load_npz, save_npz
from dad3dheads.headmodel.model import content_hash
from tests.helpers import make_flame_arrays, write_flame_pickle

# a minimal fake FLAME: 60 vertices, two triangles (none of the authors' files needed)
FACES = np.array([[0, 1, 2], [1, 2, 3]])


def _pickle(path, seed, **change):
    arrays = make_flame_arrays(FACES, seed=seed, num_vertices=60)
    arrays.update(change)
    write_flame_pickle(path, arrays)
    return path


def test_flame_hash_names_the_content(tmp_path):
    a = load_flame_pickle(_pickle(tmp_path / "a.pkl", seed=0))
    again = load_flame_pickle(tmp_path / "a.pkl")
    copy = load_head_model(f"flame:{_pickle(tmp_path / 'copy.pkl', seed=0)}")
    b = load_flame_pickle(_pickle(tmp_path / "b.pkl", seed=1))
    h = a.metadata["content_sha256"]
    assert len(h) == 64 and int(h, 16) >= 0
    assert h == content_hash(a)
    # the same model, read again or from another file: the same identity
    assert again.metadata["content_sha256"] == h
    assert copy.metadata["content_sha256"] == h
    # another model: another identity
    assert b.metadata["content_sha256"] != h


def test_each_defining_array_changes_the_hash(tmp_path):
    base = make_flame_arrays(FACES, seed=0, num_vertices=60)
    h0 = load_flame_pickle(_pickle(tmp_path / "base.pkl", seed=0)).metadata["content_sha256"]
    kintree = base["kintree_table"].copy()
    kintree[0, 4] = 2  # the right eye hangs off the jaw
    changes = {
        "v_template": base["v_template"] + 1e-4,
        "shapedirs": base["shapedirs"] * 1.01,
        "posedirs": base["posedirs"] * 1.01,
        "J_regressor": base["J_regressor"] * 0.5,
        "weights": base["weights"][:, ::-1].copy(),
        "f": FACES[:, ::-1].astype(np.uint32),
        "kintree_table": kintree,
    }
    hashes = {h0}
    for key, value in changes.items():
        path = _pickle(tmp_path / f"{key}.pkl", seed=0, **{key: value})
        h = load_flame_pickle(path).metadata["content_sha256"]
        assert h not in hashes, key
        hashes.add(h)
    # the split of shapedirs into identity and expression is part of the model
    split = load_flame_pickle(tmp_path / "base.pkl", num_shape_components=200)
    assert split.metadata["content_sha256"] != h0


def test_a_float32_npz_copy_keeps_the_identity(tmp_path):
    data = load_flame_pickle(_pickle(tmp_path / "m.pkl", seed=5))
    save_npz(data, tmp_path / "m.npz", float_dtype=np.float32)
    back = load_npz(tmp_path / "m.npz")
    assert back.metadata["content_sha256"] == data.metadata["content_sha256"]
    assert content_hash(back) == data.metadata["content_sha256"]
