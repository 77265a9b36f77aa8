"""``dad3d``: one command, one verb per flow (``dad3d --help``).

Building the parser imports no numpy, torch or Lightning (each verb imports what
it needs when it runs), so ``dad3d --help``, ``--version`` and every verb's
``--help`` answer at once.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import re
import sys
import traceback
from collections.abc import Sequence

from .. import __version__
from ..errors import Dad3dError, UsageError
from . import (
    annotate_cmd,
    assets_cmd,
    benchmark_cmd,
    dataset_cmd,
    demo_cmd,
    export_cmd,
    fit_cmd,
    headmodel_cmd,
    predict_cmd,
    synth_cmd,
    train_cmd,
)
from ._args import join_number_lists

#: where a bug is reported
REPORT_URL = "the project's issue tracker"
#: a ``section.key=value`` override, as ``dad3d train`` takes them
_OVERRIDE = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)+=")
#: options whose value may start with ``-`` (a negative number list)
_NUMBER_LIST_OPTIONS = ("--bbox", "--yaw-steps", "--pitch-steps")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dad3d",
        description="3D head alignment from a single image (DAD-3DHeads): the dataset "
        "format and a synthetic-data engine, DAD-3DNet training and inference, and the "
        "benchmark.",
    )
    parser.add_argument("--version", action="version", version=f"dad3d {__version__}")
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="progress messages (-v) and debug logging (-vv); warnings and errors only by default",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    assets_cmd.register(sub)
    headmodel_cmd.register(sub)
    dataset_cmd.register(sub)
    synth_cmd.register(sub)
    benchmark_cmd.register(sub)
    train_cmd.register(sub)
    predict_cmd.register(sub)
    export_cmd.register(sub)
    fit_cmd.register(sub)
    demo_cmd.register(sub)
    annotate_cmd.register(sub)
    return parser


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str]) -> argparse.Namespace:
    """Parse as users type: ``section.key=value`` overrides anywhere among the flags of a
    verb that takes them, ``--bbox -500,-500,100,100`` without ``=``."""
    args, extra = parser.parse_known_args(join_number_lists(argv, _NUMBER_LIST_OPTIONS))
    if extra:
        overrides = getattr(args, "overrides", None)
        unknown = [t for t in extra if overrides is None or not _OVERRIDE.match(t)]
        if unknown:
            parser.error(f"unrecognized arguments: {' '.join(unknown)}")
        args.overrides = list(overrides or []) + extra
    return args


def _configure_logging(verbose: int) -> None:
    level = logging.DEBUG if verbose >= 2 else logging.INFO if verbose == 1 else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    # (Lightning, imported later by the verbs that train or load checkpoints, is made
    # to follow this level: dad3dheads.train)


def main(argv: Sequence[str] | None = None) -> int:
    for stream in (sys.stdout, sys.stderr):  # a file name that is not UTF-8 is shown, not fatal
        with contextlib.suppress(AttributeError, ValueError):
            stream.reconfigure(errors="backslashreplace")  # type: ignore[union-attr]
    parser = build_parser()
    args = parse_args(parser, sys.argv[1:] if argv is None else list(argv))
    _configure_logging(args.verbose)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        raise  # the reader went away (| head): entry_point ends quietly, not an error
    except (Dad3dError, OSError) as exc:
        # the project's errors name the file and what was expected; show them as one line
        _flush_quietly()
        print(f"dad3d {args.command}: error: {_message(exc)}", file=sys.stderr)
        return 2 if isinstance(exc, UsageError) else 1
    except KeyboardInterrupt:
        _flush_quietly()
        print(f"dad3d {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception:
        # anything else is a bug: keep its traceback, and say where to report it
        _flush_quietly()
        traceback.print_exc()
        print(
            f"dad3d {args.command}: internal error (a bug in dad3d {__version__}, not in "
            f"your input): please report it to {REPORT_URL} with the command line and the "
            "traceback above",
            file=sys.stderr,
        )
        return 70


def _message(exc: BaseException) -> str:
    """One line: the project's message, or ``PATH: what the system said`` for an OSError."""
    if isinstance(exc, OSError) and not isinstance(exc, Dad3dError) and exc.strerror:
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror.lower()}"
    return " ".join(str(exc).split())


def _flush_quietly() -> None:
    with contextlib.suppress(BrokenPipeError, ValueError):
        sys.stdout.flush()


def entry_point() -> int:
    """The ``dad3d`` script: :func:`main`, quiet when its reader goes away (``| head``)."""
    try:
        code = main()
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        # the reader closed the pipe: say nothing more (Python would print an error at
        # exit flushing stdout), as other command-line tools do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(entry_point())
