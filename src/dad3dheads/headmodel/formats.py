"""Head-model files: FLAME pickles (read only) and the project's own ``.npz`` format.

* a user's FLAME pickle (FLAME 2020 ``generic_model.pkl``, FLAME 2023
  ``flame2023.pkl`` / ``flame2023_Open.pkl``), read through the restricted
  unpickler (chumpy is never needed): :func:`load_flame_pickle`;
* the project's ``.npz`` format, which the built-in open head model uses:
  :func:`save_npz` / :func:`load_npz`.

Every loader returns a validated :class:`~dad3dheads.headmodel.modeldata.HeadModelData`.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse

from ..defaults import FLAME_ENV
from ..errors import InputError
from ..io import NPY_ERRORS, atomic_path
from .errors import HeadModelFileError
from .modeldata import FLAME_JOINT_NAMES, HeadModelData, content_hash
from .safe_pickle import safe_load_pickle

__all__ = [
    "FLAME_SHAPE_COMPONENTS",
    "MODEL_ARRAYS",
    "NPZ_FORMAT_VERSION",
    "load_flame_pickle",
    "load_npz",
    "save_npz",
]

#: FLAME's ``shapedirs`` holds 300 identity components, then the expression ones.
FLAME_SHAPE_COMPONENTS = 300
NPZ_FORMAT_VERSION = 1
#: the arrays of a head model, as stored in the project's .npz format
MODEL_ARRAYS = (
    "v_template",
    "shapedirs",
    "exprdirs",
    "posedirs",
    "j_regressor",
    "lbs_weights",
    "parents",
    "faces",
)


def _array(raw: dict[str, Any], key: str, path: Path, dtype: Any = np.float64) -> np.ndarray:
    if key not in raw:
        raise HeadModelFileError(path, f"missing key {key!r} (found: {', '.join(sorted(raw))})")
    value = raw[key]
    if scipy.sparse.issparse(value):
        value = value.toarray()
    try:
        return np.ascontiguousarray(np.asarray(value, dtype=dtype))
    except (TypeError, ValueError) as exc:
        raise HeadModelFileError(path, f"key {key!r} is not a numeric array ({exc})") from exc


def load_flame_pickle(
    path: str | Path, *, num_shape_components: int = FLAME_SHAPE_COMPONENTS
) -> HeadModelData:
    """Load a FLAME pickle (2020 or 2023) without chumpy.

    Args:
        path: ``generic_model.pkl``, ``flame2023.pkl`` or ``flame2023_Open.pkl``.
        num_shape_components: how many leading ``shapedirs`` columns are
            identity; the rest are expression (300 for every FLAME release).

    Returns:
        Validated :class:`HeadModelData`, with ``metadata["content_sha256"]``
        (:func:`content_hash`): a checkpoint trained on one FLAME file refuses
        another, or the same file read with another ``num_shape_components``.
    """
    path = Path(path)
    if not path.is_file():
        raise HeadModelFileError(
            path,
            "FLAME model file not found. Download FLAME from https://flame.is.tue.mpg.de "
            f"(licence required) and pass its path, or set {FLAME_ENV}",
        )
    raw = safe_load_pickle(path)
    if not isinstance(raw, dict):
        raise HeadModelFileError(path, f"expected a dict of FLAME arrays, got {type(raw).__name__}")
    shapedirs = _array(raw, "shapedirs", path)
    if shapedirs.ndim != 3 or shapedirs.shape[2] < num_shape_components:
        raise HeadModelFileError(
            path,
            f"shapedirs must be (V, 3, >= {num_shape_components}) "
            f"({num_shape_components} shape + expression components), got {shapedirs.shape}",
        )
    posedirs = _array(raw, "posedirs", path)
    if posedirs.ndim == 2:  # (P, V*3) flattened, as some exports store it
        V = shapedirs.shape[0]
        if posedirs.shape[1] != V * 3:
            raise HeadModelFileError(
                path, f"posedirs must be (V, 3, P) or (P, {V * 3}), got {posedirs.shape}"
            )
        posedirs = posedirs.T.reshape(V, 3, -1)
    kintree = _array(raw, "kintree_table", path, np.int64)
    if kintree.ndim != 2 or kintree.shape[0] != 2:
        raise HeadModelFileError(path, f"kintree_table must be (2, J), got {kintree.shape}")
    parents = kintree[0].copy()
    parents[0] = -1
    J = parents.shape[0]
    names = FLAME_JOINT_NAMES if J == 5 else tuple(f"joint{j}" for j in range(J))
    data = HeadModelData(
        name=f"flame:{path.name}",
        v_template=_array(raw, "v_template", path),
        shapedirs=np.ascontiguousarray(shapedirs[:, :, :num_shape_components]),
        exprdirs=np.ascontiguousarray(shapedirs[:, :, num_shape_components:]),
        posedirs=posedirs,
        j_regressor=_array(raw, "J_regressor", path),
        lbs_weights=_array(raw, "weights", path),
        parents=parents,
        faces=_array(raw, "f", path, np.int64),
        joint_names=names,
        source=str(path),
    )
    data.validate()
    return replace(data, metadata={"content_sha256": content_hash(data)})


def save_npz(
    data: HeadModelData,
    path: str | Path,
    *,
    compressed: bool = True,
    float_dtype: type = np.float64,
) -> None:
    """Write the project's ``.npz`` head-model format (atomically).

    ``float_dtype=np.float32`` halves the file; :func:`load_npz` always
    returns float64.
    """
    path = Path(path)
    arrays: dict[str, np.ndarray] = {}
    for key in MODEL_ARRAYS:
        value = getattr(data, key)
        arrays[key] = value.astype(float_dtype) if value.dtype.kind == "f" else value
    meta = {
        "format_version": NPZ_FORMAT_VERSION,
        "name": data.name,
        "joint_names": list(data.joint_names),
        "metadata": data.metadata,
        "extras": sorted(data.extras),
    }
    arrays["meta_json"] = np.array(json.dumps(meta, sort_keys=True))
    for key, value in data.extras.items():
        if key in arrays:
            raise InputError(f"extra array name {key!r} clashes with a model array")
        arrays[key] = value
    with atomic_path(path) as tmp, tmp.open("wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)  # type: ignore[arg-type]


def load_npz(path: str | Path) -> HeadModelData:
    """Read the project's ``.npz`` head-model format."""
    path = Path(path)
    if not path.is_file():
        raise HeadModelFileError(path, "head-model .npz file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            raw = {k: z[k] for k in z.files}
    except NPY_ERRORS as exc:
        raise HeadModelFileError(path, f"not a readable .npz file ({exc})") from exc
    if "meta_json" not in raw:
        raise HeadModelFileError(path, "missing 'meta_json': not a dad3dheads head-model file")
    try:
        meta = json.loads(str(raw["meta_json"]))
    except json.JSONDecodeError as exc:
        raise HeadModelFileError(path, f"'meta_json' is not valid JSON ({exc})") from exc
    if meta.get("format_version") != NPZ_FORMAT_VERSION:
        raise HeadModelFileError(
            path, f"format_version {meta.get('format_version')!r}, expected {NPZ_FORMAT_VERSION}"
        )
    arrays = {}
    for key in MODEL_ARRAYS:
        dtype = np.int64 if key in ("parents", "faces") else np.float64
        arrays[key] = _array(raw, key, path, dtype)
    extras = {k: raw[k] for k in meta.get("extras", []) if k in raw}
    missing = [k for k in meta.get("extras", []) if k not in raw]
    if missing:
        raise HeadModelFileError(path, f"missing extra arrays listed in meta_json: {missing}")
    data = HeadModelData(
        name=str(meta.get("name", path.stem)),
        joint_names=tuple(meta.get("joint_names", FLAME_JOINT_NAMES)),
        source=str(path),
        extras=extras,
        metadata=dict(meta.get("metadata", {})),
        **arrays,
    )
    data.validate()
    return data
