"""Writing files atomically: a reader never sees a half-written file.

The ground floor of the package (standard library at import, numpy when writing JSON): every layer
that writes results (the dataset writer, the benchmark, the synthetic-data
engine, the command line) writes through these.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["atomic_write_bytes", "atomic_write_json", "shown_path"]


def shown_path(path: str | os.PathLike[str]) -> str:
    """``path`` as text every JSON writer and terminal takes: a file name's bytes that are
    not UTF-8 (held by Python as lone surrogates) are written ``\\xNN``."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")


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
