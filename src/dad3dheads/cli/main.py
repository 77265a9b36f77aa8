"""``dad3d``: one command, one verb per flow (``dad3d --help``)."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from .. import __version__
from . import (
    assets_cmd,
    benchmark_cmd,
    dataset_cmd,
    demo_cmd,
    headmodel_cmd,
    predict_cmd,
    synth_cmd,
    train_cmd,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dad3d",
        description="3D head alignment from a single image (DAD-3DHeads): datasets, "
        "DAD-3DNet, the benchmark and the annotation tool.",
    )
    parser.add_argument("--version", action="version", version=f"dad3d {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    assets_cmd.register(sub)
    headmodel_cmd.register(sub)
    dataset_cmd.register(sub)
    synth_cmd.register(sub)
    benchmark_cmd.register(sub)
    train_cmd.register(sub)
    predict_cmd.register(sub)
    demo_cmd.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError, KeyError) as exc:
        # library errors name the file and what was expected; show them as one line
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"dad3d {args.command}: error: {message}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
