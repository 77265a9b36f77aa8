"""Argument types for the command line: each checks its range and says what it expected.

Standard library only (``dad3d --help`` imports no numpy or torch). argparse prints a
type's :class:`argparse.ArgumentTypeError` as ``dad3d VERB: error: argument --flag: ...``
and exits with status 2, before any work starts.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable, Sequence
from pathlib import Path

from ..errors import InputError

#: a comma-separated list of numbers, any of them negative (``-500,-500,100,100``)
_NUMBER_LIST = re.compile(r"^-[\d.]+(e[-+]?\d+)?(,[-+]?[\d.]+(e[-+]?\d+)?)+$", re.IGNORECASE)


def int_in(
    low: int, high: int | None = None, what: str = "a whole number", unit: str = ""
) -> Callable[[str], int]:
    """An ``int`` type within ``[low, high]`` (no upper bound when ``high`` is None)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < low or (high is not None and value > high):
            where = f"at least {low}" if high is None else f"in [{low}, {high}]"
            raise argparse.ArgumentTypeError(f"must be {where}{unit}, got {text!r}")
        return value

    parse.__name__ = "int"
    return parse


def int_at_least(low: int, what: str = "a whole number") -> Callable[[str], int]:
    """An ``int`` type that refuses values below ``low``."""
    return int_in(low, None, what)


def float_in(
    low: float,
    high: float,
    what: str = "a number",
    *,
    low_open: bool = False,
) -> Callable[[str], float]:
    """A finite ``float`` type within ``[low, high]`` (``(low, high]`` with ``low_open``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        above = value > low if low_open else value >= low
        if not (math.isfinite(value) and above and value <= high):
            bracket = "(" if low_open else "["
            raise argparse.ArgumentTypeError(
                f"must lie in {bracket}{low:g}, {high:g}], got {text!r}"
            )
        return value

    parse.__name__ = "float"
    return parse


#: a detector confidence
probability = float_in(0.0, 1.0, "a confidence in (0, 1]", low_open=True)


def add_score_threshold(parser: argparse.ArgumentParser) -> None:
    """``--score-threshold``: the face detector's confidence, for the verbs that detect."""
    parser.add_argument(
        "--score-threshold",
        type=probability,
        default=0.8,
        help="the detector's confidence threshold, in (0, 1] (default 0.8)",
    )


def add_landmark_protocol(parser: argparse.ArgumentParser) -> None:
    """``--protocol``: the layout of a set of real-photo landmark files."""
    from ..defaults import LANDMARK_PROTOCOLS

    parser.add_argument(
        "--protocol",
        choices=LANDMARK_PROTOCOLS,
        default="generic",
        help="the files' layout: generic (a JSON file, or a folder of 68-point .pts), ibug "
        "(300-W's folders of image + .pts), aflw2000-3d (its .mat files), aflw21 (AFLW's "
        "21-point JSON Lines with yaw labels); default generic",
    )


def add_aflw_split(parser: argparse.ArgumentParser, what: str) -> None:
    """``--split``: the split of an AFLW-21 annotations file (``--protocol aflw21``) that the
    verb ``what``s (import, score)."""
    from ..defaults import LANDMARK_SPLITS

    parser.add_argument(
        "--split",
        choices=LANDMARK_SPLITS,
        default="all",
        help=f"--protocol aflw21: the split of its annotations file to {what} (default all)",
    )


def add_jaw_choice(parser: argparse.ArgumentParser) -> None:
    """``--jaw``: where the 68 landmarks' jaw line goes (``Predictor(jaw=...)``)."""
    from ..defaults import JAW_LINES

    parser.add_argument(
        "--jaw",
        choices=JAW_LINES,
        default="contour",
        help="the jaw line of landmarks_68: contour (default), on the face's visible "
        "silhouette as 2D landmark sets draw it; 3d, the head model's fixed points "
        "(landmarks_68_3d has them either way)",
    )


def join_number_lists(argv: Sequence[str], options: Sequence[str]) -> list[str]:
    """``--bbox -500,-500,100,100`` as ``--bbox=-500,...``: argparse takes a value that
    starts with ``-`` and is not a plain negative number for an unknown option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if token in options and i + 1 < len(argv) and _NUMBER_LIST.match(argv[i + 1]):
            out.append(f"{token}={argv[i + 1]}")
            i += 2
            continue
        out.append(token)
        i += 1
    return out


def check_output_folder(out: Path) -> None:
    """``out`` must be a folder, or a path where one can be made: checked before any work."""
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot make the folder ({exc.strerror})") from None
    if not os.access(out, os.W_OK):
        raise InputError(f"--out {out}: folder is not writable")


def check_output_file(out: Path, suffixes: tuple[str, ...]) -> None:
    """``out`` must be a file path with one of ``suffixes`` in a folder that exists or can be
    made: checked before any work."""
    if out.suffix.lower() not in suffixes:
        raise InputError(f"--out {out}: expected a {' or '.join(suffixes)} file")
    if out.is_dir():
        raise InputError(f"--out {out}: is a folder; expected a {' or '.join(suffixes)} file")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot make its folder ({exc.strerror})") from None
    if not os.access(out.parent, os.W_OK):
        raise InputError(f"--out {out}: folder {out.parent} is not writable")
