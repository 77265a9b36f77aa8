"""``dad3d predict-dataset --checkpoint CKPT --dataset ROOT --split S --out sub.json``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..data import SPLITS


def register(sub: Any) -> None:
    p = sub.add_parser("predict-dataset", help="predict a dataset split: a benchmark submission")
    p.add_argument("--checkpoint", required=True, help="a dad3d train checkpoint")
    p.add_argument("--dataset", type=Path, required=True)
    p.add_argument("--split", choices=SPLITS, default="test")
    p.add_argument("--out", type=Path, required=True, help="sub.json or sub.npz")
    p.add_argument("--batch-size", type=int, default=32)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..train.predict import load_checkpoint, predict_dataset, write_submission

    module = load_checkpoint(args.checkpoint)
    sub = predict_dataset(module, args.dataset, args.split, args.batch_size)
    write_submission(sub, args.out)
    print(f"wrote {args.out} ({len(sub)} predictions)")
    return 0
