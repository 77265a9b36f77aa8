"""``dad3d export onnx``: the network and its head-model decoder as one ONNX graph.

The parser imports nothing heavy: torch and the exporter load when the verb runs.
The graph, its outputs and the metadata contract: :mod:`dad3dheads.model.onnx_export`
and ``docs/inference.md``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ._args import check_output_file

_CKPT_HELP = (
    "a dad3d train checkpoint, or a shipped model by name (synthetic); default: the shipped "
    "default model"
)


def _batch(text: str) -> int | None:
    """``dynamic`` -> ``None`` (any batch), else a positive batch size."""
    if text == "dynamic":
        return None
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected dynamic or a whole number of crops, got {text!r}"
        ) from None
    from ..defaults import MAX_FIXED_BATCH

    if not 1 <= value <= MAX_FIXED_BATCH:
        raise argparse.ArgumentTypeError(
            f"a fixed batch is 1 to {MAX_FIXED_BATCH} crops (dynamic: any), got {text!r}"
        )
    return value


def register(sub: Any) -> None:
    p = sub.add_parser(
        "export",
        help="export the network for other runtimes (ONNX)",
        description="Export the network for other runtimes: dad3d export onnx.",
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True
    o = verbs.add_parser(
        "onnx",
        help="the network and head-model decoder as one .onnx graph, its contract in metadata",
        description="Export DAD-3DNet with its head-model decoder as one ONNX graph: "
        "normalised crops in; the parameter vector, the model-space and crop-pixel mesh, 68 "
        "landmarks, rotation and camera out. The metadata records the preprocessing (input "
        "size, normalisation, crop policy) and the head model's identity and content hash; "
        "dad3d predict --backend onnx --onnx FILE runs it, and docs/inference.md says how to "
        "use it without dad3dheads. The opset written is one that the installed onnxruntime runs.",
    )
    o.add_argument("--checkpoint", help=_CKPT_HELP)
    o.add_argument("--out", type=Path, required=True, help="the .onnx file to write")
    o.add_argument(
        "--batch",
        type=_batch,
        default=None,
        metavar="dynamic|N",
        help="dynamic (default: any number of crops per run, which test-time views need) "
        "or a fixed batch size",
    )
    o.add_argument("--label", default="", help="a label for the metadata (default: the model's)")
    o.add_argument("--json", action="store_true", help="print the metadata written as JSON")
    o.set_defaults(func=run_export_onnx)


def run_export_onnx(args: argparse.Namespace) -> int:
    """Load the checkpoint, export it, print where and what."""
    check_output_file(args.out, (".onnx",))
    from ..inference.default_model import resolve_checkpoint
    from ..model.checkpoint import load_model
    from ..model.onnx_export import export_onnx

    model = load_model(resolve_checkpoint(args.checkpoint))
    info = export_onnx(model, args.out, batch=args.batch, label=args.label)
    if args.json:
        print(json.dumps({"out": str(info.path), "metadata": info.metadata}, indent=2))
    else:
        size = info.path.stat().st_size / 1e6
        batch = "dynamic" if info.batch is None else info.batch
        print(f"wrote {info.path} ({size:.1f} MB, batch {batch})")
    return 0
