"""``dad3d synth``: a synthetic dataset in the published DAD-3DHeads layout."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..defaults import MAX_ANTIALIAS, MAX_RENDER_SIDE, MAX_SIZE, MIN_SIZE
from ..errors import InputError
from ..extras import require
from ._args import int_in

_count = int_in(0)
_size = int_in(MIN_SIZE, MAX_SIZE, " px")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "synth",
        help="write a synthetic dataset (images, annotations, attributes) in the published layout",
        description="Render random heads (identity, expression, pose, camera, light, "
        "background, occluders, degradation) with ground truth in the DAD-3DHeads format. "
        "Attributes are true by construction (definitions: dad3dheads.synth.scene). "
        "Deterministic for a seed, whatever the number of workers.",
    )
    p.add_argument(
        "--out", required=True, type=Path, help="ROOT (DAD-3DHeadsDataset is made in it)"
    )
    p.add_argument("--train", type=_count, default=0, help="training samples (default 0)")
    p.add_argument("--val", type=_count, default=0, help="validation samples (default 0)")
    p.add_argument("--test", type=_count, default=0, help="test samples (default 0)")
    p.add_argument(
        "--seed", type=int_in(0), default=0, help="the data's seed: same seed, same data"
    )
    p.add_argument("--head-model", default="open", help="open (default), flame:PATH or npz:PATH")
    p.add_argument("--assets", help="the authors' index files (needed with a FLAME model)")
    p.add_argument(
        "--size",
        type=_size,
        nargs=2,
        default=(384, 384),
        metavar=("W", "H"),
        help=f"image size in pixels, {MIN_SIZE} to {MAX_SIZE} (default 384 384)",
    )
    p.add_argument("--workers", type=int_in(1), default=1, help="rendering processes (default 1)")
    p.add_argument(
        "--antialias",
        type=int_in(1, MAX_ANTIALIAS),
        default=2,
        help=f"supersampling factor, 1 to {MAX_ANTIALIAS} (default 2)",
    )
    p.add_argument(
        "--style",
        choices=["portrait", "classic"],
        default="portrait",
        help="portrait (default): hair, beards, neck and shoulders, glasses, hats, masks, "
        "photo-like backgrounds, camera effects; classic: the bald heads of the "
        "synthetic-only model's data (same heads and poses for a seed)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the splits asked for when they exist (others are kept); the old "
        "split stays whole until the new one is complete",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    require("synth", "dad3d synth")
    counts = {"train": args.train, "val": args.val, "test": args.test}
    if sum(counts.values()) <= 0:
        raise InputError("nothing to do: give --train, --val and/or --test counts")
    width, height = args.size
    if max(width, height) * args.antialias > MAX_RENDER_SIDE:
        raise InputError(
            f"--size {width} {height} with --antialias {args.antialias} renders "
            f"{max(width, height) * args.antialias} px a side, at most {MAX_RENDER_SIDE}: "
            "lower --size or --antialias"
        )
    from ..synth import SynthConfig, synthesize

    cfg = SynthConfig(
        head_model=args.head_model,
        assets_dir=args.assets,
        width=width,
        height=height,
        seed=args.seed,
        antialias=args.antialias,
        style=args.style,
    )
    # an interrupt is main()'s to report ("dad3d synth: interrupted", exit 130); the
    # staged samples are removed on the way out and the old dataset is kept
    files = synthesize(
        args.out,
        counts,
        cfg,
        workers=args.workers,
        overwrite=args.overwrite,
        progress=not args.no_progress,
    )
    for split, path in files.items():
        print(f"wrote {path} ({counts[split]} samples)")
    return 0
