"""Head-model data in the FLAME layout, and its loaders.

A head model is a template mesh with linear shape, expression and pose-
corrective blendshapes, a joint regressor and linear-blend-skinning weights
over a kinematic tree (FLAME: 5 joints global, neck, jaw, left eye, right eye).
Units are metres; model space is y up with the face toward +z
(``docs/conventions.md``, "Head-model space").

Sources:

* a user's FLAME pickle (FLAME 2020 ``generic_model.pkl``, FLAME 2023
  ``flame2023.pkl`` / ``flame2023_Open.pkl``), read through the restricted
  unpickler (chumpy is never needed);
* the project's own ``.npz`` format (:func:`save_npz` / :func:`load_npz`),
  which the built-in open head model uses;
* a head model known by name (``open``): a package registers a loader with
  :func:`register_head_model_loader`. The built-in names are listed in
  :data:`BUILTIN_HEAD_MODELS` with the module that registers each, imported
  (by its dotted name) the first time the name is asked for: this package
  never imports the packages above it.

A model's identity is :func:`content_hash`, stored as
``metadata["content_sha256"]`` (computed at build time for the open model,
at load time for a FLAME pickle): a checkpoint records it and refuses a head
model with another.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse

from ..defaults import FLAME_ENV
from ..errors import InputError
from .errors import HeadModelFileError
from .safe_pickle import safe_load_pickle

__all__ = [
    "BUILTIN_HEAD_MODELS",
    "FLAME_ENV",
    "FLAME_JOINT_NAMES",
    "FLAME_SHAPE_COMPONENTS",
    "MODEL_ARRAYS",
    "NPZ_FORMAT_VERSION",
    "HeadModelData",
    "content_hash",
    "head_model_names",
    "load_flame_pickle",
    "load_head_model",
    "load_npz",
    "register_head_model_loader",
    "save_npz",
]

FLAME_JOINT_NAMES = ("global", "neck", "jaw", "left_eye", "right_eye")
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
#: the built-in named head models and the module (dotted name) that registers each
#: one's loader when imported; ``load_head_model(name)`` imports it on first use
BUILTIN_HEAD_MODELS: dict[str, str] = {"open": "dad3dheads.openhead"}
#: the spec kinds :func:`load_head_model` reads itself: no loader may take these names
_RESERVED_NAMES = ("flame", "npz")


@dataclass(frozen=True, eq=False)
class HeadModelData:
    """The arrays of a FLAME-layout head model (numpy, float64 / int64).

    Attributes:
        name: a short identifier (for example ``"flame:generic_model.pkl"``).
        v_template: ``(V, 3)`` template vertices, metres.
        shapedirs: ``(V, 3, S)`` identity blendshapes.
        exprdirs: ``(V, 3, E)`` expression blendshapes.
        posedirs: ``(V, 3, 9 * (J - 1))`` pose correctives, driven by the
            flattened ``R - I`` of every joint but the root, in joint order.
        j_regressor: ``(J, V)`` dense joint regressor.
        lbs_weights: ``(V, J)`` skinning weights.
        parents: ``(J,)`` parent of each joint, ``-1`` for the root.
        faces: ``(F, 3)`` triangles (vertex indices, counter-clockwise seen
            from outside).
        joint_names: ``J`` names.
        source: where the model was read from.
        extras: other named arrays stored with the model (vertex sets,
            landmark embeddings, UVs, ...), untouched by the layer.
        metadata: JSON-serialisable provenance.
    """

    name: str
    v_template: np.ndarray
    shapedirs: np.ndarray
    exprdirs: np.ndarray
    posedirs: np.ndarray
    j_regressor: np.ndarray
    lbs_weights: np.ndarray
    parents: np.ndarray
    faces: np.ndarray
    joint_names: tuple[str, ...] = FLAME_JOINT_NAMES
    source: str = ""
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.parents.shape[0])

    @property
    def num_shape(self) -> int:
        return int(self.shapedirs.shape[2])

    @property
    def num_expression(self) -> int:
        return int(self.exprdirs.shape[2])

    def validate(self) -> None:
        """Check every array's shape and content; raise one clear error if wrong."""
        where = self.source or self.name
        V = self.v_template.shape[0] if self.v_template.ndim == 2 else -1
        J = self.parents.shape[0] if self.parents.ndim == 1 else -1

        def fail(msg: str) -> None:
            raise HeadModelFileError(where, msg)

        if self.v_template.ndim != 2 or self.v_template.shape[1] != 3 or V < 3:
            fail(f"v_template must be (V, 3), got {self.v_template.shape}")
        if J < 1:
            fail(f"parents must be (J,) with J >= 1, got {self.parents.shape}")
        expected = {
            "shapedirs": (V, 3, None),
            "exprdirs": (V, 3, None),
            "posedirs": (V, 3, 9 * (J - 1)),
            "j_regressor": (J, V),
            "lbs_weights": (V, J),
            "faces": (None, 3),
        }
        for key, want in expected.items():
            arr = getattr(self, key)
            ok = arr.ndim == len(want) and all(
                w is None or s == w for s, w in zip(arr.shape, want, strict=True)
            )
            if not ok:
                shown = "(" + ", ".join("*" if w is None else str(w) for w in want) + ")"
                fail(
                    f"{key} must have shape {shown} for {V} vertices and {J} joints, "
                    f"got {arr.shape}"
                )
        if len(self.joint_names) != J:
            fail(f"{len(self.joint_names)} joint names for {J} joints")
        if self.parents[0] != -1 or any(
            not (0 <= int(p) < j) for j, p in enumerate(self.parents[1:], start=1)
        ):
            fail(
                "parents must start with -1 and list earlier joints only, "
                f"got {self.parents.tolist()}"
            )
        if self.faces.size and (self.faces.min() < 0 or self.faces.max() >= V):
            fail(f"faces index vertices outside 0..{V - 1}")
        for key in (
            "v_template",
            "shapedirs",
            "exprdirs",
            "posedirs",
            "j_regressor",
            "lbs_weights",
        ):
            if not np.isfinite(getattr(self, key)).all():
                fail(f"{key} contains non-finite values")


def content_hash(data: HeadModelData) -> str:
    """SHA-256 over the model's arrays (float32-rounded) and extras, in a fixed order.

    The arrays: ``v_template``, ``shapedirs``, ``exprdirs``, ``posedirs``,
    ``j_regressor``, ``lbs_weights`` (as float32), then ``parents`` and ``faces``
    (as int64), then each extra array by sorted name (name, then bytes as stored).
    Rounding to float32 makes a model and its float32 ``.npz`` copy one identity.
    """
    h = hashlib.sha256()
    for key in ("v_template", "shapedirs", "exprdirs", "posedirs", "j_regressor", "lbs_weights"):
        h.update(np.ascontiguousarray(getattr(data, key), dtype=np.float32).tobytes())
    h.update(np.ascontiguousarray(data.parents, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(data.faces, dtype=np.int64).tobytes())
    for key in sorted(data.extras):
        h.update(key.encode())
        h.update(np.ascontiguousarray(data.extras[key]).tobytes())
    return h.hexdigest()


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
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)  # type: ignore[arg-type]
    os.replace(tmp, path)


def load_npz(path: str | Path) -> HeadModelData:
    """Read the project's ``.npz`` head-model format."""
    path = Path(path)
    if not path.is_file():
        raise HeadModelFileError(path, "head-model .npz file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            raw = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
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


#: named head models: name -> a function that loads it (:func:`register_head_model_loader`)
_LOADERS: dict[str, Callable[[], HeadModelData]] = {}


def register_head_model_loader(name: str, loader: Callable[[], HeadModelData]) -> None:
    """Make ``load_head_model(name)`` return ``loader()``.

    The hook for packages that ship a head model (``dad3dheads.openhead``
    registers ``open`` when imported). ``name`` is a plain word: no ``:`` or
    path separator, not ``flame`` or ``npz``. A later registration of the same
    name replaces the earlier one.
    """
    if (
        not isinstance(name, str)
        or not name
        or name != name.strip()
        or any(c in name for c in ":/\\")
        or name in _RESERVED_NAMES
        or name.endswith((".pkl", ".npz"))
    ):
        raise InputError(
            f"head model name {name!r}: expected a plain word (no ':' or path "
            f"separator, not {' or '.join(_RESERVED_NAMES)}, no .pkl / .npz ending)"
        )
    if not callable(loader):
        raise InputError(f"head model {name!r}: the loader must be callable, got {loader!r}")
    _LOADERS[name] = loader


def head_model_names() -> list[str]:
    """The names :func:`load_head_model` accepts alone: the built-in and registered ones."""
    return sorted(set(BUILTIN_HEAD_MODELS) | set(_LOADERS))


def _named_loader(name: str) -> Callable[[], HeadModelData] | None:
    """The loader registered for ``name``, importing its built-in module first if needed."""
    if name not in _LOADERS and name in BUILTIN_HEAD_MODELS:
        importlib.import_module(BUILTIN_HEAD_MODELS[name])
        if name not in _LOADERS:
            raise RuntimeError(
                f"{BUILTIN_HEAD_MODELS[name]} was imported for the head model {name!r} "
                "but registered no loader for it"
            )
    return _LOADERS.get(name)


def load_head_model(spec: str | Path) -> HeadModelData:
    """Load a head model: ``open``, ``flame:PATH``, ``npz:PATH``, ``flame`` or a path.

    ``open`` is the built-in open head model shipped with the package; other
    names are those registered with :func:`register_head_model_loader`.
    ``flame`` alone reads the path from the ``DAD3D_FLAME`` environment
    variable. A bare path is read by its extension (``.pkl`` FLAME, ``.npz``).
    """
    text = str(spec)
    loader = _named_loader(text)
    if loader is not None:
        return loader()
    kind, _, rest = text.partition(":")
    if kind == "flame" and not rest:
        env = os.environ.get(FLAME_ENV)
        if not env:
            raise HeadModelFileError(
                "flame", f"no FLAME path given and {FLAME_ENV} is not set; use flame:PATH"
            )
        return load_flame_pickle(env)
    if kind == "flame":
        return load_flame_pickle(rest)
    if kind == "npz":
        return load_npz(rest)
    path = Path(text)
    if path.suffix == ".pkl":
        return load_flame_pickle(path)
    if path.suffix == ".npz":
        return load_npz(path)
    raise InputError(
        f"unknown head model {text!r}: expected {', '.join(head_model_names())}, "
        f"flame:PATH, npz:PATH, 'flame' (with {FLAME_ENV} set) or a .pkl / .npz path"
    )
