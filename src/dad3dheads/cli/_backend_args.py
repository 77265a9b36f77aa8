"""``dad3d predict``'s network backend and fast path: ``--backend``, ``--onnx``, ``--fast``,
``--detect-size``.

Standard library only at import (the parser must not load torch or onnxruntime); the
settings are resolved when the verb runs (:func:`backend_settings`), into keyword
arguments of :class:`~dad3dheads.inference.predictor.Predictor`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._args import int_in

#: the detection sizes ``--detect-size`` takes (pixels: the side of the square whose area
#: the detector's copy of a photo stays under)
DETECT_SIZE_RANGE = (64, 65536)


def add_backend_choice(parser: argparse.ArgumentParser, default: str = "onnx") -> None:
    """Add ``--backend`` and ``--onnx`` to ``parser`` (predict: ``default`` onnx, as
    ``Predictor``'s; predict-dataset: torch)."""
    parser.add_argument(
        "--backend",
        choices=("torch", "onnx"),
        default=None,
        help=f"run the network as its ONNX graph in onnxruntime or in torch (default "
        f"{default}; the same outputs within float32 rounding, onnx about twice as fast on "
        "a CPU; without --onnx the checkpoint is exported once into a cache, about half a "
        "minute, said on stderr)",
    )
    parser.add_argument(
        "--onnx",
        type=Path,
        metavar="FILE",
        help="the .onnx file exported from this checkpoint (dad3d export onnx); implies "
        "--backend onnx",
    )


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--backend``, ``--onnx``, ``--fast`` and ``--detect-size`` to ``parser``."""
    add_backend_choice(parser)
    parser.add_argument(
        "--fast",
        action="store_true",
        help="the fast path: the shipped fast model (96 px crops) unless --checkpoint is "
        "given, one network pass per face (--no-flip --shift 0, one zoom), the ONNX backend, "
        "detection on a copy of at most 256 x 256 pixels (docs/inference.md: its speed and "
        "accuracy)",
    )
    parser.add_argument(
        "--detect-size",
        type=int_in(*DETECT_SIZE_RANGE, "a number of pixels"),
        metavar="PX",
        help="detect faces on a copy reduced by a whole factor to at most PX x PX pixels "
        "(default 512, RetinaFace's largest anchor: faces from 1/32 of the photo's side are "
        "found; --fast: 256); faces under about 16 px in that copy are missed (2048: down "
        "to 1/128)",
    )


def checkpoint_for(args: argparse.Namespace) -> str | None:
    """The checkpoint ``predict`` loads: ``--checkpoint``, else the shipped fast model with
    ``--fast``, else ``None`` (the shipped default)."""
    if args.checkpoint:
        return str(args.checkpoint)
    if args.fast:
        from ..inference.default_model import FAST_MODEL

        return FAST_MODEL
    return None


def backend_choice(args: argparse.Namespace) -> dict[str, Any]:
    """``{"backend": ..., "onnx": ...}`` from ``--backend`` and ``--onnx`` (the keys given
    only); ``--onnx`` with ``--backend torch`` is an ``InputError``."""
    if args.onnx is not None:
        if args.backend == "torch":
            raise InputError(f"--onnx {args.onnx}: an ONNX file needs --backend onnx, not torch")
        return {"backend": "onnx", "onnx": args.onnx}
    return {} if args.backend is None else {"backend": args.backend}


def refuse_backend_flags(args: argparse.Namespace, where: str) -> None:
    """An ``InputError`` when a backend or fast-path flag is given to a mode that runs the
    torch path with its own settings (``where`` names it), instead of ignoring it."""
    given = [
        flag
        for flag, value in (
            ("--fast", args.fast),
            ("--backend", args.backend),
            ("--onnx", args.onnx),
            ("--detect-size", args.detect_size),
        )
        if value
    ]
    if given:
        raise InputError(f"{where} takes none of {', '.join(given)} (the torch path only)")


def backend_settings(args: argparse.Namespace) -> dict[str, Any]:
    """``Predictor`` keyword arguments from the parsed flags: the test-time views (flip,
    zooms, shift; all off with ``--fast``), the backend, the ONNX file and the detection
    size."""
    from ..inference.predictor import FAST_SETTINGS

    settings: dict[str, Any] = {"flip": args.flip, "zooms": args.zoom, "shift": args.shift}
    if args.fast:
        settings.update(FAST_SETTINGS)  # one pass, one zoom, detection at 256 px
    settings.update(backend_choice(args))
    if args.detect_size is not None:
        settings["detect_max_pixels"] = args.detect_size * args.detect_size
    return settings
