"""Writing files atomically (a reader never sees a half-written file), and reading text files
with one named error for every way they can fail.

:func:`atomic_path` is the one way a file is written: a temporary file beside it, fsynced,
renamed over it, the folder fsynced (:func:`atomic_write_bytes` and
:func:`atomic_write_json` write through it). :func:`staged_dir` makes a folder appear
whole, :func:`staged_files` moves a set of new files into a folder together.

Layer 1 (standard library, ``defaults`` and ``errors`` at import, numpy when writing
JSON): every layer that writes results (the dataset writer, the benchmark, the
synthetic-data engine, the command line) writes through these, and the evaluations' text
formats read through :func:`read_text`. :func:`collect_images` is the one folder walk of
the commands that take photos (``predict``, ``annotate init``).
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
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Self

from .defaults import IMAGE_SUFFIXES

__all__ = [
    "NPY_ERRORS",
    "AtomicPath",
    "Staged",
    "StagedDir",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_json",
    "collect_images",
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
        _fsync_file(path)


def _fsync_file(path: str | os.PathLike[str]) -> None:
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


class Staged:
    """An output made under a temporary name and then committed or discarded whole
    (:class:`AtomicPath`, :class:`StagedDir`, the video writer): as a context manager a
    clean exit commits and an error discards."""

    def commit(self) -> Path:
        """Put the output in place; returns its path."""
        raise NotImplementedError

    def discard(self) -> None:
        """Remove the temporary output; what was in place stays."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind: type[BaseException] | None, *_: object) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()


class _Beside(Staged):
    """A temporary file or folder (``make``) beside ``path``, moved in by :meth:`_move_in`
    on :meth:`commit`; what :class:`AtomicPath` and :class:`StagedDir` share."""

    def __init__(self, path: str | os.PathLike[str], suffix: str, make: Callable[[Path], object]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = _temporary(self.path, suffix, make)
        self._done = False

    def __enter__(self) -> Path:  # type: ignore[override]
        return self.tmp

    def _move_in(self) -> None:
        raise NotImplementedError

    def commit(self) -> Path:
        if self._done:
            raise RuntimeError(f"{self.path}: already committed or discarded")
        try:
            self._move_in()
        except BaseException:
            self.discard()
            raise
        self._done = True
        fsync_dir(self.path.parent)
        return self.path


class AtomicPath(_Beside):
    """A file that appears at ``path`` whole or not at all (:func:`atomic_path`).

    ``tmp`` is an empty temporary file in ``path``'s folder, made when this is (its name
    ends in ``path``'s suffix, for writers that read the format from it). Write it by
    its name, then :meth:`commit` (the file fsynced, renamed over ``path``, the folder
    fsynced) or :meth:`discard` (the temporary file removed, ``path`` as it was). As a
    context manager, a clean exit commits and an error discards."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path, Path(path).suffix, lambda p: os.close(_create(p)))

    def _move_in(self) -> None:
        _fsync_file(self.tmp)
        os.replace(self.tmp, self.path)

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


class StagedDir(_Beside):
    """A folder that appears at ``path`` whole or not at all (:func:`staged_dir`).

    ``tmp`` is an empty temporary folder beside ``path``. Fill it, then :meth:`commit`:
    every file in it is fsynced, an existing ``path`` is moved aside (with ``replace``;
    without it only an empty folder may stand there, taken over by the rename), the folder
    renamed to ``path``, the parent fsynced and the old one removed. :meth:`discard`
    removes the temporary folder. As a context manager, a clean exit commits and an error
    discards."""

    def __init__(self, path: str | os.PathLike[str], *, replace: bool = True) -> None:
        super().__init__(path, "", os.mkdir)
        self.replace = replace

    def _move_in(self) -> None:
        _fsync_tree(self.tmp)
        if not (self.replace and os.path.lexists(self.path)):
            os.rename(self.tmp, self.path)
            return
        old = _temporary(self.path, ".old", os.mkdir)
        try:
            os.replace(self.path, old / self.path.name)
            try:
                os.rename(self.tmp, self.path)
            except BaseException:
                os.replace(old / self.path.name, self.path)
                raise
            fsync_dir(self.path.parent)  # the new folder in place before the old one goes
        finally:
            if os.path.lexists(self.path):  # else the old folder stays (hidden), not lost
                shutil.rmtree(old, ignore_errors=True)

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


def collect_images(inputs: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> list[Path]:
    """Files as given and folders' images (:data:`~dad3dheads.defaults.IMAGE_SUFFIXES`,
    sorted, hidden files left out), each file once however often it is named (directly or
    through its folder); no input, a missing path or a folder without images is an
    :class:`~dad3dheads.errors.InputError` naming it."""
    from .errors import InputError

    items = [inputs] if isinstance(inputs, str | os.PathLike) else list(inputs)
    if not items:
        raise InputError("no images given")
    files: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(
                f
                for f in p.iterdir()
                if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES and not f.name.startswith(".")
            )
            if not found:
                raise InputError(f"{p}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            files.extend(found)
        elif p.is_file():
            files.append(p)
        else:
            raise InputError(f"{p}: no such file or folder")
    unique: dict[Path, Path] = {}
    for f in files:
        unique.setdefault(f.resolve(), f)
    return list(unique.values())
