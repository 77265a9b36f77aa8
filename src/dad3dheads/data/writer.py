"""Writing datasets in the published layout: atomically, one sample at a time, and
whole splits at once (:class:`StagedSplits`)."""

from __future__ import annotations

import contextlib
import io
import logging
import os
import shutil
import signal
import socket
import threading
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import atomic_write_bytes, atomic_write_json, fsync_dir
from .format import (
    DATASET_DIR,
    SPLITS,
    Annotation,
    DatasetFormatError,
    Record,
    normalise_attributes,
    split_file,
)

__all__ = [
    "PARTIAL_DIR",
    "PARTIAL_MARKER",
    "StagedSplits",
    "check_splits_writable",
    "dataset_dir_of",
    "encode_png",
    "prepare_dataset_dir",
    "write_sample",
    "write_split",
]

log = logging.getLogger(__name__)

#: the folder inside a dataset where :class:`StagedSplits` writes splits until they are whole
PARTIAL_DIR = ".dad3d-partial"
#: the file that marks that folder as unfinished work (and names the process writing it)
PARTIAL_MARKER = "INCOMPLETE.txt"


def encode_png(image: np.ndarray) -> bytes:
    """``(H, W, 3)`` uint8 RGB to PNG bytes."""
    from PIL import Image

    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise InputError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=3)
    return buf.getvalue()


def dataset_dir_of(root: str | Path) -> Path:
    """``ROOT/DAD-3DHeadsDataset`` (or ``ROOT`` itself when it is that folder); reads nothing."""
    root = Path(root)
    return root if root.name == DATASET_DIR else root / DATASET_DIR


def _check_split_names(splits: Iterable[str]) -> tuple[str, ...]:
    out = tuple(splits)
    for split in out:
        if split not in SPLITS:
            raise InputError(f"split must be one of {SPLITS}, got {split!r}")
    if len(set(out)) != len(out):
        raise InputError(f"a split is named twice in {list(out)}")
    return out


def _refuse_split_files(dataset_dir: Path, splits: tuple[str, ...]) -> None:
    existing = [split_file(dataset_dir, s) for s in splits if split_file(dataset_dir, s).exists()]
    if existing:
        others = ", ".join(str(p) for p in existing[1:])
        also = f" (so does {others})" if others else ""
        raise DatasetFormatError(
            existing[0],
            f"already exists{also}; refusing to overwrite a dataset (pass --overwrite, or "
            "overwrite=True, to replace these splits)",
        )


def check_splits_writable(root: str | Path, splits: Iterable[str], overwrite: bool = False) -> Path:
    """The dataset folder of ``root``, once sure that writing ``splits`` replaces nothing
    unless ``overwrite``: the error names every existing split file. A split folder with
    files but no split file is refused too (:class:`StagedSplits` replaces it whole).
    Writes nothing."""
    names = _check_split_names(splits)
    dataset_dir = dataset_dir_of(root)
    if overwrite:
        return dataset_dir
    _refuse_split_files(dataset_dir, names)
    for split in names:
        folder = dataset_dir / split
        if folder.is_dir() and any(folder.iterdir()):
            raise DatasetFormatError(
                folder,
                f"has files but no {split}.json; refusing to replace it (pass --overwrite, or "
                "overwrite=True, to replace this folder)",
            )
    return dataset_dir


def prepare_dataset_dir(root: str | Path, splits: Iterable[str], overwrite: bool = False) -> Path:
    """``ROOT/DAD-3DHeadsDataset``, refusing to overwrite existing split files.

    Samples written there replace files in place; :class:`StagedSplits` replaces whole
    splits, and only once they are complete."""
    names = _check_split_names(splits)
    dataset_dir = dataset_dir_of(root)
    if not overwrite:
        _refuse_split_files(dataset_dir, names)
    dataset_dir.mkdir(parents=True, exist_ok=True)
    return dataset_dir


def write_sample(
    dataset_dir: Path,
    split: str,
    item_id: str,
    image: np.ndarray,
    annotation: Annotation | None,
    bbox: tuple[float, float, float, float],
    attributes: dict[str, Any] | None,
) -> Record:
    """Write ``images/<ID>.png`` and ``annotations/<ID>.json``; return the record."""
    if attributes is not None:
        _, problems = normalise_attributes(attributes, item_id)
        if problems:
            raise InputError(f"{item_id}: {problems[0]}")
    img_rel = f"{split}/images/{item_id}.png"
    atomic_write_bytes(dataset_dir / img_rel, encode_png(image))
    ann_rel = None
    if annotation is not None:
        ann_rel = f"{split}/annotations/{item_id}.json"
        atomic_write_json(dataset_dir / ann_rel, annotation.to_json())
    return Record(
        item_id=item_id,
        img_path=img_rel,
        bbox=tuple(float(v) for v in bbox),  # type: ignore[arg-type]
        annotation_path=ann_rel,
        attributes=attributes,
    )


def write_split(dataset_dir: Path, split: str, records: list[Record]) -> Path:
    """Write ``<split>/<split>.json`` atomically (last, after every sample is on disk)."""
    ids = [r.item_id for r in records]
    if len(set(ids)) != len(ids):
        raise InputError(f"duplicate item ids in split {split!r}")
    path = split_file(dataset_dir, split)
    atomic_write_json(path, [r.to_json() for r in records])
    return path


class StagedSplits:
    """Whole splits written beside a dataset and swapped in only once complete.

    Samples go to :attr:`dir` (``DATASET/.dad3d-partial/new``) under the paths they will
    have in the dataset, so their records need no rewriting. :meth:`commit` writes the
    split files there, then renames each split folder into place (the old one aside
    first, with SIGINT / SIGTERM held meanwhile) and removes the old folders last, after
    the new split files are in place. Until then the dataset is untouched: an interrupted
    run leaves it as it was and removes its partial folder on the way out; after a hard
    kill the folder stays, marked by ``INCOMPLETE.txt``, and the next run removes it. The
    dataset's other splits are never touched; a split folder that is a link is replaced
    by a folder, and what it linked to is left alone::

        with StagedSplits(root, ["train"], overwrite=True) as staged:
            records = [write_sample(staged.dir, "train", ...), ...]
            staged.commit({"train": records})
    """

    def __init__(self, root: str | Path, splits: Iterable[str], *, overwrite: bool = False):
        self.splits = _check_split_names(splits)
        self.overwrite = overwrite
        self.dataset_dir = dataset_dir_of(root)
        self.partial = self.dataset_dir / PARTIAL_DIR
        #: where samples are written (``write_sample(staged.dir, split, ...)``)
        self.dir = self.partial / "new"
        self._old = self.partial / "old"
        self._state = "new"  # -> "staging" -> "committed" -> "done"

    def __enter__(self) -> StagedSplits:
        self.begin()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._state == "staging":
            self.discard()
            if exc_type is not None:
                log.warning(
                    "%s: no split replaced (the run stopped before its splits were complete)",
                    self.dataset_dir,
                )
        elif self._state == "committed":  # stopped while removing the replaced splits
            log.warning(
                "%s: the splits %s were replaced (complete); stopped while removing the old ones",
                self.dataset_dir,
                ", ".join(self.splits),
            )
            self._remove_partial()
            self._state = "done"

    def begin(self) -> None:
        """Check, clear what an earlier killed run left, and make the partial folder.
        Nothing is written when a check fails."""
        if self._state != "new":
            raise RuntimeError("StagedSplits.begin() called twice")
        owner = _live_owner(self.partial)
        if owner is not None:
            raise DatasetFormatError(
                self.partial,
                f"another run (pid {owner}) is writing this dataset; wait for it to end "
                "(or delete this folder if no such run is going on)",
            )
        self._restore_old_splits()  # a run killed in the middle of its swap
        check_splits_writable(self.dataset_dir, self.splits, self.overwrite)
        if os.path.lexists(self.partial):
            log.warning("removing what an interrupted run left in %s", self.partial)
            self._remove_partial()
        self.dir.mkdir(parents=True)
        (self.partial / PARTIAL_MARKER).write_text(
            f"INCOMPLETE: a dad3d run is writing the splits {', '.join(self.splits)} of this "
            "dataset here.\nThe dataset's own splits beside this folder stay as they were "
            "until the run completes;\nthis folder is removed when the run ends, or by the "
            "next run if it was killed.\nDelete it freely when no dad3d run is writing this "
            f"dataset.\nowner: host={socket.gethostname()} pid={os.getpid()}\n"
        )
        self._state = "staging"

    def commit(self, records: Mapping[str, list[Record]]) -> dict[str, Path]:
        """Write the split files, swap the splits in, remove the old ones; return the
        split files."""
        if self._state != "staging":
            raise RuntimeError("StagedSplits.commit() needs begin() first, and runs once")
        missing = [s for s in self.splits if s not in records]
        if missing:
            raise InputError(f"no records for the splits {missing}")
        for split in self.splits:
            write_split(self.dir, split, records[split])
        self._old.mkdir(exist_ok=True)
        with _signals_held():
            swapped: list[str] = []
            try:
                for split in self.splits:
                    target = self.dataset_dir / split
                    if os.path.lexists(target):
                        os.rename(target, self._old / split)
                    os.rename(self.dir / split, target)
                    swapped.append(split)
            except BaseException:
                for split in swapped:  # all or none
                    with contextlib.suppress(OSError):
                        os.rename(self.dataset_dir / split, self.dir / split)
                self._restore_old_splits()
                raise
            self._state = "committed"
        fsync_dir(self.dataset_dir)
        self._remove_partial()
        self._state = "done"
        return {s: split_file(self.dataset_dir, s) for s in self.splits}

    def discard(self) -> None:
        """Remove the partial folder; the dataset stays as it was."""
        self._restore_old_splits()
        self._remove_partial()
        self._state = "done"

    def _restore_old_splits(self) -> None:
        for split in SPLITS:
            old, target = self._old / split, self.dataset_dir / split
            if os.path.lexists(old) and not os.path.lexists(target):
                log.warning("restoring %s (an interrupted run had moved it aside)", target)
                os.rename(old, target)

    def _remove_partial(self) -> None:
        """Samples first, the marker last: an interrupted removal stays marked."""
        if self.partial.is_symlink():
            self.partial.unlink()
            return
        for sub in (self.dir, self._old):
            if sub.is_symlink():
                sub.unlink()
            elif sub.exists():
                shutil.rmtree(sub)
        if self.partial.exists():
            shutil.rmtree(self.partial)


def _live_owner(partial: Path) -> int | None:
    """The pid of a running process on this host that owns ``partial``, if any."""
    if os.name != "posix":  # os.kill(pid, 0) would end the process on Windows
        return None
    try:
        text = (partial / PARTIAL_MARKER).read_text()
    except (OSError, UnicodeDecodeError):
        return None
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if line.startswith("owner:"):
            for item in line.split()[1:]:
                key, _, value = item.partition("=")
                fields[key] = value
    try:
        pid = int(fields.get("pid", ""))
    except ValueError:
        return None
    if fields.get("host") != socket.gethostname() or pid == os.getpid() or pid <= 0:
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:  # alive, another user's
        return pid
    except OSError:
        return None
    return pid


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP until the block is done, then act on them as
    before (main thread only): a Ctrl-C lands after the block, never half-way. Their
    handlers are swapped rather than the signals masked, since a signal to the process
    may reach any of its threads."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def hold(signum: int, frame: Any) -> None:
        if signum not in caught:
            caught.append(signum)

    previous: dict[int, Any] = {}
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        signum = getattr(signal, name, None)
        if signum is None or signal.getsignal(signum) is None:  # absent, or set outside Python
            continue
        previous[signum] = signal.signal(signum, hold)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in caught:
            signal.raise_signal(signum)
