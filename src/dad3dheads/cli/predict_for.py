"""``dad3d predict --for now|stirling|biwi ROOT --out PRED``: what each outside benchmark
reads (the work and the layouts: :mod:`dad3dheads.inference.evaluation`).

Runs ``dad3d predict``'s pipeline with its checkpoint, flip, zoom, shift and focal
options, on the torch network with full-size detection as the submissions were made
(:data:`~dad3dheads.inference.evaluation.EVALUATION_SETTINGS`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import InputError
from ._args import check_output_folder


def run_predict_for(args: argparse.Namespace) -> int:
    """``dad3d predict --for KIND ROOT --out PRED``."""
    from ..inference import Predictor, RetinaFaceDetector, resolve_checkpoint
    from ..inference.evaluation import EVALUATION_SETTINGS, predict_for_benchmark

    kind = args.benchmark_for
    if len(args.inputs) != 1:
        raise InputError(
            f"--for {kind} takes one input, the dataset's folder (or BIWI's .npz), got "
            f"{len(args.inputs)}"
        )
    if args.bbox:
        raise InputError(f"--for {kind} takes its boxes from the dataset or a detector, not --bbox")
    root = Path(args.inputs[0])
    check_output_folder(args.out)
    predictor = Predictor.load(
        resolve_checkpoint(args.checkpoint),  # a file: the flags' settings, not a preset's
        detector=RetinaFaceDetector(score_threshold=args.score_threshold),
        focal_length=args.focal,
        flip=args.flip,
        zooms=args.zoom,
        shift=args.shift,
        **EVALUATION_SETTINGS,
    )
    run = predict_for_benchmark(
        predictor, kind, root, args.out, args.batch_size, progress=not args.no_progress
    )
    for key, why in list(run.failed.items())[:10]:
        print(f"{key}: {why}", file=sys.stderr)
    summary = {"out": str(args.out), "predicted": run.predicted, "failed": len(run.failed)}
    if args.json:
        print(json.dumps({**summary, "failures": run.failed}, indent=2))
    else:
        print(f"wrote {run.predicted} {kind} predictions to {args.out}; {len(run.failed)} failed")
    return 0
