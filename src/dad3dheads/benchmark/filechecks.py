"""The strict reading and checks that the ground-truth and submission files share.

JSON is parsed with every repeated key found (parsers keep the last of repeated
keys silently, which would drop a repeated id unseen); ids must be unique, arrays
of the expected shape, numbers finite and within :data:`MAX_COORDINATE`. Every
refusal is a :class:`SubmissionError` naming the file, id and field.
:mod:`dad3dheads.benchmark.io` reads the files with these.
"""

from __future__ import annotations

import gc
import json
import re
from collections import Counter
from collections.abc import Iterable, Iterator
from contextlib import contextmanager, suppress
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = [
    "MAX_COORDINATE",
    "SubmissionError",
    "as_float64",
    "check_values",
    "count_json_keys",
    "gc_paused",
    "key_count",
    "numeric_array",
    "parse_json",
    "parse_json_bytes",
    "read_bytes",
    "refuse_duplicate_ids",
    "refuse_ragged",
    "refuse_repeated_keys",
]

#: the largest magnitude a coordinate may have: far beyond any pixel or length
#: unit (a head in nanometres is ~2e8), and small enough that squared distances
#: stay finite even in float32 (whose squares overflow above ~1.8e19)
MAX_COORDINATE = 1e12
#: a JSON object key, for counting the keys a JSON text writes (duplicate check)
_JSON_KEY = re.compile(rb'"(?:[^"\\]|\\.)*"\s*:')


class SubmissionError(InputError):
    """A malformed file or entry (the message names the file, id and field)."""


@contextmanager
def gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector (as it was before, afterwards).

    For parsing: JSON values hold no reference cycles, and reference counting frees
    them. A test-set file parses into tens of millions of lists and floats; with the
    collector running, each collection of the oldest generation walks them all again,
    a third of the parse or more.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise SubmissionError(f"{path}: cannot read ({exc.strerror})") from exc


def parse_json_bytes(data: bytes | bytearray, path: Path) -> Any:
    """The JSON value of ``data``, parsed with the cyclic GC paused (:func:`gc_paused`)."""
    try:
        import orjson

        with gc_paused():
            return orjson.loads(data)
    except ImportError:  # pragma: no cover - orjson is a dependency
        return json.loads(data)
    except ValueError as exc:
        raise SubmissionError(f"{path}: invalid or truncated JSON ({exc})") from exc


def parse_json(path: Path) -> Any:
    return parse_json_bytes(read_bytes(path), path)


def count_json_keys(data: bytes | bytearray) -> int:
    """The object keys a JSON text writes (a string followed by a colon)."""
    return sum(1 for _ in _JSON_KEY.finditer(data))


def key_count(obj: Any) -> int:
    """Keys of ``obj`` and of the objects nested in it through objects (lists not walked)."""
    n, stack = 0, [obj]
    while stack:
        o = stack.pop()
        if isinstance(o, dict):
            n += len(o)
            stack.extend(v for v in o.values() if isinstance(v, dict))
    return n


def refuse_repeated_keys(data: bytes | bytearray, parsed: dict[str, Any], path: Path) -> None:
    """A :class:`SubmissionError` if the JSON text repeats an id (or a field of an entry).

    JSON parsers keep the last of repeated keys silently. Counting the keys the
    text writes costs ~1 % of the parse; only when that count differs from the
    parsed one is the text parsed again, keeping every key, to name the repeats.
    """
    if count_json_keys(data) == key_count(parsed):
        return
    repeats: dict[int, list[str]] = {}  # id() of a parsed object -> its repeated keys
    top: list[tuple[str, Any]] = []

    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        nonlocal top
        top = pairs  # the outermost object closes last
        obj = dict(pairs)
        if len(obj) < len(pairs):
            repeats[id(obj)] = _repeated(k for k, _ in pairs)
        return obj

    outer = json.loads(data, object_pairs_hook=hook)
    ids = repeats.get(id(outer), [])
    if ids:
        more = f" and {len(ids) - 5} more" if len(ids) > 5 else ""
        raise SubmissionError(
            f"{path}: duplicate id(s) {', '.join(ids[:5])}{more}: each id must appear once"
        )
    for key, value in top:
        if id(value) in repeats:
            raise SubmissionError(
                f"{path} [{key}]: repeats the field(s) {', '.join(repeats[id(value)])}: "
                "each must appear once"
            )


def _repeated(ids: Iterable[str]) -> list[str]:
    return [i for i, c in Counter(ids).items() if c > 1]


def refuse_duplicate_ids(ids: list[str], path: Path) -> None:
    dup = _repeated(ids)
    if dup:
        more = f" and {len(dup) - 5} more" if len(dup) > 5 else ""
        raise SubmissionError(
            f"{path}: duplicate id(s) {', '.join(dup[:5])}{more}: each id must appear once"
        )


def as_float64(value: Any) -> np.ndarray:
    """``np.asarray(value, dtype=np.float64)``, in half the time for a list of lists of
    one length (a vertex array as parsed).

    Both make a float64 of each number with numpy's ``PyArray_Pack``, so the values
    (strings, booleans and ``None`` included) are the same; only the walk differs,
    and whatever the fast walk cannot take goes to ``np.asarray`` itself.
    """
    if type(value) is list and value and set(map(type, value)) == {list}:
        widths = set(map(len, value))
        if len(widths) == 1 and (width := widths.pop()):
            with suppress(Exception):  # a nested list, a dict: np.asarray says what
                flat = np.fromiter(chain.from_iterable(value), np.float64, len(value) * width)
                return flat.reshape(len(value), width)
    return np.asarray(value, dtype=np.float64)


def numeric_array(value: Any, shape: tuple[int | None, ...], where: str) -> np.ndarray:
    try:
        arr = as_float64(value)
    except (TypeError, ValueError):
        raise SubmissionError(f"{where}: not a numeric array") from None
    if arr.ndim != len(shape) or any(
        w is not None and s != w for s, w in zip(arr.shape, shape, strict=True)
    ):
        want = "x".join("N" if w is None else str(w) for w in shape)
        raise SubmissionError(f"{where}: expected shape {want}, got {arr.shape}")
    check_values(arr, where)
    return arr


def check_values(arr: np.ndarray, where: str) -> None:
    if not np.isfinite(arr).all():
        raise SubmissionError(f"{where}: contains NaN or inf")
    if arr.size and (peak := float(np.abs(arr).max())) > MAX_COORDINATE:
        raise SubmissionError(
            f"{where}: a value of magnitude {peak:.3g}, expected at most {MAX_COORDINATE:.0e}"
        )


def refuse_ragged(arrays: dict[str, np.ndarray], n: int, path: Path) -> None:
    for key, arr in arrays.items():
        if arr.ndim == 0 or len(arr) != n:
            raise SubmissionError(
                f"{path}: array {key!r} holds {len(arr) if arr.ndim else 0} entries, "
                f"expected one per id ({n})"
            )
