import importlib.util
import os
import pickle

import numpy as np
import pytest

from dad3dheads.headmodel import (
    HeadModelFileError,
    HeadModelLayer,
    UnsafePickleError,
    load_flame_pickle,
    load_head_model,
    load_npz,
    safe_load_pickle,
    save_npz,
)
from tests.helpers import make_flame_arrays, write_flame_pickle


class Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned > /dev/null",))


@pytest.mark.assets
def test_chumpy_pickle_loads_without_chumpy(flame_pickle):
    assert importlib.util.find_spec("chumpy") is None, "chumpy must not be installed"
    path, arrays = flame_pickle
    data = load_flame_pickle(path)
    assert data.num_vertices == 5023 and data.num_shape == 300 and data.num_expression == 100
    np.testing.assert_array_equal(data.v_template, arrays["v_template"])
    np.testing.assert_array_equal(data.exprdirs, arrays["shapedirs"][:, :, 300:])
    np.testing.assert_array_equal(data.j_regressor, arrays["J_regressor"].toarray())
    assert data.parents.tolist() == [-1, 0, 1, 1, 1]
    assert data.faces.shape == (9976, 3)


def test_pickle_with_other_class_is_refused(tmp_path):
    path = tmp_path / "generic_model.pkl"
    path.write_bytes(pickle.dumps({"v_template": Evil()}, protocol=2))
    with pytest.raises(UnsafePickleError, match=r"generic_model\.pkl.*posix\.system|os\.system"):
        load_flame_pickle(path)
    path.write_bytes(pickle.dumps({"x": Evil()}, protocol=0))
    with pytest.raises(UnsafePickleError, match="refusing"):
        safe_load_pickle(path)


def test_missing_truncated_and_malformed_files(tmp_path):
    with pytest.raises(HeadModelFileError, match=r"not found.*flame\.is\.tue\.mpg\.de"):
        load_flame_pickle(tmp_path / "nope.pkl")
    bad = tmp_path / "trunc.pkl"
    bad.write_bytes(pickle.dumps({"a": np.zeros(100)}, protocol=2)[:50])
    with pytest.raises(HeadModelFileError, match=r"trunc\.pkl: not a readable pickle"):
        load_flame_pickle(bad)
    arrays = make_flame_arrays(np.array([[0, 1, 2]]), seed=1, num_vertices=50)
    del arrays["weights"]
    write_flame_pickle(tmp_path / "noweights.pkl", arrays)
    with pytest.raises(HeadModelFileError, match="missing key 'weights'"):
        load_flame_pickle(tmp_path / "noweights.pkl")
    arrays = make_flame_arrays(np.array([[0, 1, 2]]), seed=1, num_vertices=50)
    arrays["posedirs"] = arrays["posedirs"][:40]
    write_flame_pickle(tmp_path / "badpose.pkl", arrays)
    with pytest.raises(
        HeadModelFileError, match=r"badpose\.pkl: posedirs must have shape \(50, 3, 36\)"
    ):
        load_flame_pickle(tmp_path / "badpose.pkl")


def test_npz_round_trip_and_errors(tmp_path):
    arrays = make_flame_arrays(np.array([[0, 1, 2], [1, 2, 3]]), seed=2, num_vertices=60)
    write_flame_pickle(tmp_path / "m.pkl", arrays)
    data = load_flame_pickle(tmp_path / "m.pkl")
    out = tmp_path / "m.npz"
    extras = {"vertex_set:head": np.arange(10)}
    from dataclasses import replace

    save_npz(replace(data, extras=extras, metadata={"licence": "test"}), out)
    back = load_head_model(f"npz:{out}")
    for key in ("v_template", "shapedirs", "exprdirs", "posedirs", "j_regressor", "lbs_weights"):
        np.testing.assert_array_equal(getattr(back, key), getattr(data, key))
    assert back.metadata == {"licence": "test"}
    np.testing.assert_array_equal(back.extras["vertex_set:head"], np.arange(10))
    HeadModelLayer(back)  # usable by the same layer
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(HeadModelFileError, match=r"junk\.npz: not a readable \.npz"):
        load_npz(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(HeadModelFileError, match="meta_json"):
        load_npz(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="unknown head model"):
        load_head_model("whatever:thing")


def test_flame_spec_from_environment(tmp_path, monkeypatch):
    monkeypatch.delenv("DAD3D_FLAME", raising=False)
    with pytest.raises(HeadModelFileError, match="DAD3D_FLAME is not set"):
        load_head_model("flame")
    arrays = make_flame_arrays(np.array([[0, 1, 2]]), seed=3, num_vertices=30)
    write_flame_pickle(tmp_path / "f.pkl", arrays)
    monkeypatch.setenv("DAD3D_FLAME", str(tmp_path / "f.pkl"))
    assert load_head_model("flame").num_vertices == 30


def test_flattened_posedirs_variant_loads_the_same(tmp_path):
    arrays = make_flame_arrays(np.array([[0, 1, 2]]), seed=4, num_vertices=40)
    write_flame_pickle(tmp_path / "a.pkl", arrays)
    flat = dict(arrays)
    flat["posedirs"] = arrays["posedirs"].reshape(-1, 36).T  # (36, V*3), as some exports store it
    write_flame_pickle(tmp_path / "b.pkl", flat)
    a, b = load_flame_pickle(tmp_path / "a.pkl"), load_flame_pickle(tmp_path / "b.pkl")
    np.testing.assert_array_equal(a.posedirs, b.posedirs)
