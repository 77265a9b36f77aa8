"""``dad3d synth``: a synthetic dataset in the published DAD-3DHeads layout."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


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
    p.add_argument("--train", type=int, default=0)
    p.add_argument("--val", type=int, default=0)
    p.add_argument("--test", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--head-model", default="open", help="open (default), flame:PATH or npz:PATH")
    p.add_argument("--assets", help="the authors' index files (needed with a FLAME model)")
    p.add_argument("--size", type=int, nargs=2, default=(384, 384), metavar=("W", "H"))
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--antialias", type=int, default=2, help="supersampling factor")
    p.add_argument(
        "--style",
        choices=["portrait", "classic"],
        default="portrait",
        help="portrait (default): hair, beards, neck and shoulders, glasses, hats, masks, "
        "photo-like backgrounds, camera effects; classic: the bald heads of the "
        "synthetic-only model's data (same heads and poses for a seed)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing split files")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..synth import SynthConfig, synthesize

    counts = {"train": args.train, "val": args.val, "test": args.test}
    if sum(counts.values()) <= 0:
        raise ValueError("nothing to do: give --train, --val and/or --test counts")
    cfg = SynthConfig(
        head_model=args.head_model,
        assets_dir=args.assets,
        width=args.size[0],
        height=args.size[1],
        seed=args.seed,
        antialias=args.antialias,
        style=args.style,
    )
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
