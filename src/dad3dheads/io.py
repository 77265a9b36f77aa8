"""Writing files atomically (a reader never sees a half-written file), and reading text files
with one named error for every way they can fail.

Layer 1 (standard library and ``errors`` at import, numpy when writing JSON): every layer
that writes results (the dataset writer, the benchmark, the synthetic-data engine, the
command line) writes through these, and the evaluations' text formats read through
:func:`read_text`.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

__all__ = ["NPY_ERRORS", "atomic_write_bytes", "atomic_write_json", "read_text", "shown_path"]

#: what ``numpy.load`` raises on a damaged ``.npy`` / ``.npz``: an empty file (EOFError), a
#: bad header (ValueError), a bad or cut-off archive (BadZipFile), a bad compressed member
#: (zlib.error); catch these, never a bare Exception
NPY_ERRORS: tuple[type[BaseException], ...] = (
    OSError,
    ValueError,
    EOFError,
    zipfile.BadZipFile,
    zlib.error,
)


def shown_path(path: str | os.PathLike[str]) -> str:
    """``path`` as text every JSON writer and terminal takes: a file name's bytes that are
    not UTF-8 (held by Python as lone surrogates) are written ``\\xNN``."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")


def read_text(path: str | os.PathLike[str], what: str = "the file") -> str:
    """The UTF-8 text of ``path``; a missing, unreadable or not-UTF-8 file is an
    :class:`~dad3dheads.errors.InputError` that names it and says what was expected."""
    from .errors import InputError

    shown = shown_path(path)
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{shown}: cannot read {what} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise InputError(
            f"{shown}: expected {what} as UTF-8 text, got byte 0x{exc.object[exc.start]:02x} "
            f"at offset {exc.start}"
        ) from None


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file beside ``path`` and rename: never a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_json(path: Path, obj: Any) -> None:
    """``obj`` as compact JSON (numpy scalars as numbers; NaN and infinity refused),
    written with :func:`atomic_write_bytes`."""

    import numpy as np

    def default(o: Any) -> Any:
        if isinstance(o, np.generic):
            return o.item()
        raise TypeError(f"not JSON serialisable: {type(o).__name__}")

    text = json.dumps(obj, default=default, allow_nan=False, separators=(",", ":"))
    atomic_write_bytes(path, text.encode())
