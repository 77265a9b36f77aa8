"""Writing files atomically (a reader never sees a half-written file), and reading text files
with one named error for every way they can fail.

Layer 1 (standard library and ``errors`` at import, numpy when writing JSON): every layer
that writes results (the dataset writer, the benchmark, the synthetic-data engine, the
command line) writes through these, and the evaluations' text formats read through
:func:`read_text`.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import shutil
import zipfile
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

__all__ = [
    "NPY_ERRORS",
    "AtomicPath",
    "StagedDir",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_json",
    "fsync_dir",
    "read_text",
    "shown_path",
    "staged_dir",
    "staged_files",
]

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


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """Make the renames in the folder ``path`` durable (best effort; POSIX only)."""
    if os.name != "posix":
        return
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(folder: Path) -> None:
    """Every file and folder below ``folder`` (and ``folder`` itself) on disk."""
    for here, _dirs, files in os.walk(folder):
        for name in files:
            p = Path(here, name)
            if not p.is_symlink():
                _fsync_file(p)
        fsync_dir(here)


def _create(path: Path) -> int:
    return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)


def _temporary(path: Path, suffix: str, make: Callable[[Path], object]) -> Path:
    """A new file or folder (``make``) beside ``path``, named ``.NAME.<random>.partial``
    plus ``suffix``: hidden, never a name another run uses, and made with the modes the
    umask gives (not ``tempfile``'s owner-only ones)."""
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.partial{suffix}")
        try:
            make(tmp)
        except FileExistsError:
            continue
        return tmp
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(path))


class _Staging:
    """What :class:`AtomicPath` and :class:`StagedDir` share: ``tmp``, and as a context
    manager a clean exit commits and an error discards."""

    tmp: Path

    def commit(self) -> Path:
        raise NotImplementedError

    def discard(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()


class AtomicPath(_Staging):
    """A file that appears at ``path`` whole or not at all (:func:`atomic_path`).

    ``tmp`` is an empty temporary file in ``path``'s folder, made when this is (its name
    ends in ``path``'s suffix, for writers that read the format from it). Write it by
    its name, then :meth:`commit` (the file fsynced, renamed over ``path``, the folder
    fsynced) or :meth:`discard` (the temporary file removed, ``path`` as it was). As a
    context manager, a clean exit commits and an error discards."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = _temporary(self.path, self.path.suffix, lambda p: os.close(_create(p)))
        self._done = False

    def commit(self) -> Path:
        """Move the written temporary file onto ``path``; returns ``path``."""
        if self._done:
            raise RuntimeError(f"{self.path}: already committed or discarded")
        try:
            _fsync_file(self.tmp)
            os.replace(self.tmp, self.path)
        except BaseException:
            self.discard()
            raise
        self._done = True
        fsync_dir(self.path.parent)
        return self.path

    def discard(self) -> None:
        """Remove the temporary file; ``path`` stays as it was."""
        self._done = True
        with contextlib.suppress(OSError):
            self.tmp.unlink(missing_ok=True)


def atomic_path(path: str | os.PathLike[str]) -> AtomicPath:
    """``with atomic_path(path) as tmp:`` write ``tmp`` (by its name, with any writer);
    on a clean exit it is fsynced and renamed over ``path`` and the folder fsynced, on an
    error it is removed and ``path`` is left as it was (:class:`AtomicPath`)."""
    return AtomicPath(path)


class StagedDir(_Staging):
    """A folder that appears at ``path`` whole or not at all (:func:`staged_dir`).

    ``tmp`` is an empty temporary folder beside ``path``. Fill it, then :meth:`commit`:
    every file in it is fsynced, an existing ``path`` is moved aside (with ``replace``;
    without it only an empty folder may stand there, taken over by the rename), the folder
    renamed to ``path``, the old one removed and the parent fsynced. :meth:`discard`
    removes the temporary folder. As a context manager, a clean exit commits and an error
    discards."""

    def __init__(self, path: str | os.PathLike[str], *, replace: bool = True) -> None:
        self.path = Path(path)
        self.replace = replace
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = _temporary(self.path, "", os.mkdir)
        self._done = False

    def commit(self) -> Path:
        """Swap the filled temporary folder in for ``path``; returns ``path``."""
        if self._done:
            raise RuntimeError(f"{self.path}: already committed or discarded")
        old: Path | None = None
        try:
            _fsync_tree(self.tmp)
            if self.replace and os.path.lexists(self.path):
                old = _temporary(self.path, ".old", os.mkdir)
                os.replace(self.path, old / self.path.name)
            os.rename(self.tmp, self.path)
        except BaseException:
            if old is not None and not os.path.lexists(self.path):
                with contextlib.suppress(OSError):
                    os.replace(old / self.path.name, self.path)
            self.discard()
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
            raise
        self._done = True
        fsync_dir(self.path.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.path

    def discard(self) -> None:
        """Remove the temporary folder; ``path`` stays as it was."""
        self._done = True
        shutil.rmtree(self.tmp, ignore_errors=True)


def staged_dir(path: str | os.PathLike[str], *, replace: bool = True) -> StagedDir:
    """``with staged_dir(path) as tmp:`` fill the folder ``tmp``; on a clean exit it is
    fsynced and put in ``path``'s place whole (an existing ``path`` replaced; with
    ``replace=False`` anything but an empty folder there is an ``OSError``), on an error
    it is removed (:class:`StagedDir`)."""
    return StagedDir(path, replace=replace)


@contextlib.contextmanager
def staged_files(folder: str | os.PathLike[str]) -> Iterator[Path]:
    """``with staged_files(folder) as tmp:`` write files into the temporary folder ``tmp``
    (inside ``folder``); on a clean exit each is fsynced and moved onto its name in
    ``folder``, then ``folder`` fsynced; on an error (or an interrupt before the moves)
    ``folder`` keeps its earlier files as they were. ``tmp`` is removed either way."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    tmp = _temporary(out / "dad3d", "", os.mkdir)
    try:
        yield tmp
        names = sorted(p.name for p in tmp.iterdir())
        for name in names:
            _fsync_file(tmp / name)
        for name in names:
            os.replace(tmp / name, out / name)
        fsync_dir(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """``data`` into ``path`` through :func:`atomic_path`: never a half-written file."""
    with atomic_path(path) as tmp, tmp.open("wb") as f:
        f.write(data)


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
