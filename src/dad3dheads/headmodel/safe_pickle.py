"""A restricted unpickler for FLAME model files and the authors' index files.

A pickle can run arbitrary code when loaded, so these files are never given
to :func:`pickle.load`. This unpickler resolves only the classes such files
contain (numpy arrays and scalars, scipy sparse matrices, chumpy arrays) and
maps them to inert stand-ins; any other global is refused with an error that
names the file and the class. chumpy itself is never imported.
"""

from __future__ import annotations

import _compat_pickle
import codecs
import copyreg
import io
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse

from ..errors import InputError
from .errors import HeadModelFileError

__all__ = ["UnsafePickleError", "load_npy_pickle", "safe_load_pickle", "to_numpy"]


class UnsafePickleError(HeadModelFileError):
    """The pickle references a class this loader does not allow."""


class ChumpyArray:
    """Stand-in for a ``chumpy.Ch`` object: keeps its state; the value is ``x``."""

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def value(self) -> np.ndarray:
        state = getattr(self, "state", None)
        if isinstance(state, dict):
            for key in ("x", "a", "r"):
                if isinstance(state.get(key), np.ndarray):
                    return np.asarray(state[key])
                if isinstance(state.get(key), ChumpyArray):
                    return state[key].value()
        raise InputError("chumpy object without an array value ('x')")


class SparseMatrixState:
    """Stand-in for a pickled scipy sparse matrix (any scipy version's layout)."""

    fmt = "csc"

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def to_scipy(self) -> scipy.sparse.spmatrix:
        s = self.state
        shape = tuple(s.get("_shape") or s.get("shape"))
        fmt = s.get("format", self.fmt)
        if fmt in ("csc", "csr"):
            cls = scipy.sparse.csc_matrix if fmt == "csc" else scipy.sparse.csr_matrix
            return cls((s["data"], s["indices"], s["indptr"]), shape=shape)
        if fmt == "coo":
            row = s.get("row", s.get("coords", (None, None))[0])
            col = s.get("col", s.get("coords", (None, None))[1])
            return scipy.sparse.coo_matrix((s["data"], (row, col)), shape=shape)
        raise InputError(f"unsupported sparse format {fmt!r}")


class _CsrState(SparseMatrixState):
    fmt = "csr"


class _CooState(SparseMatrixState):
    fmt = "coo"


def _numpy_reconstruct() -> Any:
    try:
        from numpy._core.multiarray import _reconstruct  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core.multiarray import _reconstruct  # type: ignore[no-redef]
    return _reconstruct


def _numpy_scalar() -> Any:
    try:
        from numpy._core.multiarray import scalar
    except ImportError:  # pragma: no cover
        from numpy.core.multiarray import scalar  # type: ignore[no-redef]
    return scalar


_ALLOWED: dict[tuple[str, str], Any] = {
    ("copyreg", "_reconstructor"): copyreg._reconstructor,  # type: ignore[attr-defined]
    ("builtins", "object"): object,
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
    # protocol-2 pickles written by Python 3 encode bytes as _codecs.encode(str, 'latin1')
    ("_codecs", "encode"): codecs.encode,
    ("collections", "OrderedDict"): __import__("collections").OrderedDict,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
}
for _mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
    _ALLOWED[(_mod, "_reconstruct")] = _numpy_reconstruct()
    _ALLOWED[(_mod, "scalar")] = _numpy_scalar()
for _mod in ("scipy.sparse.csc", "scipy.sparse._csc"):
    _ALLOWED[(_mod, "csc_matrix")] = SparseMatrixState
for _mod in ("scipy.sparse.csr", "scipy.sparse._csr"):
    _ALLOWED[(_mod, "csr_matrix")] = _CsrState
for _mod in ("scipy.sparse.coo", "scipy.sparse._coo"):
    _ALLOWED[(_mod, "coo_matrix")] = _CooState
_ALLOWED[("chumpy.ch", "Ch")] = ChumpyArray


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file: Any, source: Path) -> None:
        super().__init__(file, encoding="latin1", fix_imports=True)
        self._source = source

    def find_class(self, module: str, name: str) -> Any:
        # Python-2 names (``__builtin__``, ``copy_reg``) to their Python-3 homes.
        if (module, name) in _compat_pickle.NAME_MAPPING:
            module, name = _compat_pickle.NAME_MAPPING[(module, name)]
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise UnsafePickleError(
                self._source,
                f"refusing to load: the pickle references {module}.{name}, which is not one "
                "of the classes a FLAME model or index file contains (numpy arrays, scipy "
                "sparse matrices, chumpy arrays)",
            ) from None


def to_numpy(obj: Any) -> Any:
    """Replace chumpy and sparse stand-ins by numpy / scipy values, recursively."""
    if isinstance(obj, ChumpyArray):
        return obj.value()
    if isinstance(obj, SparseMatrixState):
        return obj.to_scipy()
    if isinstance(obj, dict):
        return type(obj)((k, to_numpy(v)) for k, v in obj.items())
    if isinstance(obj, list | tuple):
        return type(obj)(to_numpy(v) for v in obj)
    return obj


def _load_stream(stream: Any, source: Path) -> Any:
    try:
        return to_numpy(_RestrictedUnpickler(stream, source).load())
    except UnsafePickleError:
        raise
    except Exception as exc:
        raise HeadModelFileError(source, f"not a readable pickle ({exc})") from exc


def safe_load_pickle(path: str | Path) -> Any:
    """Load a (possibly Python-2, latin1) pickle through the restricted unpickler."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise HeadModelFileError(path, f"cannot read the file ({exc.strerror})") from exc
    return _load_stream(io.BytesIO(data), path)


def load_npy_pickle(path: str | Path) -> Any:
    """Load a ``.npy`` file; object arrays (pickled dicts) go through the restricted unpickler.

    Returns a plain array, or the pickled object itself for a 0-d object array.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                _, _, dtype = np.lib.format.read_array_header_1_0(f)
            else:
                _, _, dtype = np.lib.format.read_array_header_2_0(f)
            if dtype.hasobject:
                obj = _load_stream(f, path)
                if isinstance(obj, np.ndarray) and obj.shape == () and obj.dtype == object:
                    return to_numpy(obj.item())
                return obj
        return np.load(path, allow_pickle=False)
    except HeadModelFileError:
        raise
    except OSError as exc:
        raise HeadModelFileError(path, f"cannot read the file ({exc.strerror})") from exc
    except (ValueError, EOFError) as exc:  # EOFError: an empty or cut-off file
        raise HeadModelFileError(path, f"not a valid .npy file ({exc or 'no data'})") from exc
