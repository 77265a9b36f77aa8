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
    p.add_argument(
        "--from-photos",
        type=Path,
        metavar="DIR",
        help="instead of random heads: turn real photos to new poses (300W-LP's face "
        "profiling, dad3dheads.synth.profile): the head model is fitted to each photo's 68 "
        "landmarks (--landmarks), textured from the photo and rendered at each yaw / pitch "
        "step, with exact labels",
    )
    p.add_argument(
        "--landmarks",
        type=Path,
        metavar="FILE",
        help="--from-photos: the photos' 68 landmarks, a JSON list of {image, landmarks_68} "
        "(images relative to DIR; dad3d dataset import-landmarks writes this form)",
    )
    p.add_argument(
        "--split", default="train", help="--from-photos: the split written (default train)"
    )
    p.add_argument(
        "--yaw-steps",
        type=_steps,
        default=(15.0, 30.0, 45.0, 60.0),
        metavar="DEG[,DEG...]",
        help="--from-photos: yaw turns, away from the face's own yaw (default 15,30,45,60)",
    )
    p.add_argument(
        "--pitch-steps",
        type=_steps,
        default=(-20.0, 20.0),
        metavar="DEG[,DEG...]",
        help="--from-photos: pitch turns, + looks down (default -20,20)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _steps(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected degrees such as 15,30, got {text!r}") from None
    if any(not (-90 <= v <= 90) or v == 0 for v in values):
        raise argparse.ArgumentTypeError(f"each step must be non-zero, in [-90, 90]: {text!r}")
    return values


def run_from_photos(args: argparse.Namespace) -> int:
    """``--from-photos DIR --landmarks FILE``: profiled real photos into ``--out``."""
    from ..data.landmarks2d import read_landmark_json
    from ..synth.profile import ProfileConfig, profile_photos

    if args.landmarks is None:
        raise InputError("--from-photos needs --landmarks FILE (the photos' 68 landmarks)")
    if not args.from_photos.is_dir():
        raise InputError(f"{args.from_photos}: --from-photos expects a folder of photos")
    samples = read_landmark_json(args.landmarks, args.from_photos)
    missing = [s.image for s in samples if not s.image.is_file()]
    if missing:
        raise InputError(f"{args.landmarks}: {len(missing)} images are missing, e.g. {missing[0]}")
    cfg = ProfileConfig(yaw_steps=args.yaw_steps, pitch_steps=args.pitch_steps)
    path = profile_photos(
        samples, args.out, args.split, args.head_model, cfg, progress=not args.no_progress
    )
    print(f"wrote {path} (from {len(samples)} photos)")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.from_photos is not None:
        return run_from_photos(args)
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
