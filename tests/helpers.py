"""Test helpers: where the authors' index files are, and FLAME-format pickles."""

from __future__ import annotations

import os
import pickle
import sys
import types
from pathlib import Path

import numpy as np
import scipy.sparse

REPO = Path(__file__).resolve().parents[1]

#: a small DAD-3DNet for fast tests (dotted config overrides), with the release's heads
#: (the model defaults are the shipped network's)
SMALL_MODEL = [
    "model.encoder=resnet18",
    "model.image_size=64",
    "model.feature_size=32",
    "model.num_shape=10",
    "model.num_expression=52",
    "model.rotation_frame=camera",
    "model.heatmap_prior=null",
    "model.head_dropout=0.3",
    "model.pool_grid=1",
    "model.rotation_head=false",
]


def open_topology():
    """The benchmark topology of the open head model (its own vertex sets)."""
    from dad3dheads.benchmark import Topology
    from dad3dheads.headmodel import assets_from_model, load_head_model

    return Topology.from_assets(assets_from_model(load_head_model("open")), "open")


def shared_assets_dir() -> Path | None:
    """The authors' FLAME index files: $DAD3D_ASSETS or ../shared/assets/dad3dheads-static."""
    env = os.environ.get("DAD3D_ASSETS")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "assets" / "dad3dheads-static")
    for c in candidates:
        if (c / "flame_mesh_faces.pt").is_file():
            return c
    return None


def _fake_chumpy():
    """A stand-in 'chumpy.ch.Ch' class so the test pickles reference chumpy, as FLAME's do."""
    mod_root = types.ModuleType("chumpy")
    mod_ch = types.ModuleType("chumpy.ch")

    class Ch:
        pass

    Ch.__module__ = "chumpy.ch"
    Ch.__qualname__ = "Ch"
    Ch.__name__ = "Ch"
    mod_ch.Ch = Ch
    mod_root.ch = mod_ch
    return mod_root, mod_ch, Ch


def make_flame_arrays(faces: np.ndarray, seed: int = 0, num_vertices: int = 5023) -> dict:
    """Random FLAME-shaped arrays (head-sized template, small random bases)."""
    rng = np.random.default_rng(seed)
    V = num_vertices
    v_template = rng.normal(size=(V, 3)) * np.array([0.08, 0.11, 0.09])
    shapedirs = rng.normal(size=(V, 3, 400)) * 1e-3
    posedirs = rng.normal(size=(V, 3, 36)) * 1e-3
    jreg = np.zeros((5, V))
    for j in range(5):
        idx = rng.choice(V, size=30, replace=False)
        w = rng.uniform(0.1, 1.0, size=30)
        jreg[j, idx] = w / w.sum()
    weights = rng.dirichlet(np.full(5, 0.3), size=V)
    kintree = np.array([[4294967295, 0, 1, 1, 1], [0, 1, 2, 3, 4]], dtype=np.uint32)
    return {
        "v_template": v_template,
        "shapedirs": shapedirs,
        "posedirs": posedirs,
        "J_regressor": scipy.sparse.csc_matrix(jreg),
        "weights": weights,
        "kintree_table": kintree,
        "f": faces.astype(np.uint32),
        "J": jreg @ v_template,
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }


def write_flame_pickle(path: Path, arrays: dict) -> None:
    """Write ``arrays`` like FLAME's pickles: chumpy objects, scipy sparse J_regressor."""
    mod_root, mod_ch, Ch = _fake_chumpy()
    saved = {k: sys.modules.get(k) for k in ("chumpy", "chumpy.ch")}
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = mod_root, mod_ch
    try:
        out = {}
        for k, v in arrays.items():
            if k in ("v_template", "shapedirs", "posedirs", "weights"):
                obj = Ch.__new__(Ch)
                obj.__dict__.update({"x": np.asarray(v), "_dirty_vars": set(), "_itr": None})
                out[k] = obj
            else:
                out[k] = v
        with open(path, "wb") as f:
            pickle.dump(out, f, protocol=2)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
