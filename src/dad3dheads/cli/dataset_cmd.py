"""``dad3d dataset check|stats``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..data import SPLITS, check_dataset, dataset_stats, plot_stats
from ..headmodel import load_head_model


def register(sub: Any) -> None:
    p = sub.add_parser(
        "dataset", help="check a DAD-3DHeads-format dataset, or count its attributes"
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True
    c = verbs.add_parser(
        "check",
        help="report every problem, each with its file; exit 1 if any",
        description="ROOT may be the folder holding DAD-3DHeadsDataset or that folder itself.",
    )
    c.add_argument("root", type=Path)
    c.add_argument("--split", choices=SPLITS, action="append", help="(repeatable; default: all)")
    c.add_argument("--head-model", help="open, flame:PATH or npz:PATH: check vertex counts")
    c.add_argument("--json", action="store_true", help="machine-readable report")
    c.set_defaults(func=run_check)
    s = verbs.add_parser("stats", help="attribute histograms (PNG) and counts (JSON)")
    s.add_argument("root", type=Path)
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--split", choices=SPLITS, action="append")
    s.set_defaults(func=run_stats)
    sh = verbs.add_parser(
        "sheet",
        help="contact sheet: images with projected 68 landmarks, head box, pose, attributes",
    )
    sh.add_argument("root", type=Path)
    sh.add_argument("--out", type=Path, required=True)
    sh.add_argument("--split", choices=SPLITS, default="train")
    sh.add_argument("--count", type=int, default=16)
    sh.add_argument("--head-model", default="open", help="its 68-landmark embedding is used")
    sh.add_argument("--assets", help="the authors' index files (for FLAME annotations)")
    sh.set_defaults(func=run_sheet)


def run_check(args: argparse.Namespace) -> int:
    num_vertices = load_head_model(args.head_model).num_vertices if args.head_model else None
    problems, counts = check_dataset(args.root, args.split, num_vertices)
    if args.json:
        print(json.dumps({"samples": counts, "problems": [vars(p) for p in problems]}, indent=2))
    else:
        for p in problems:
            print(p)
        checked = ", ".join(f"{k}: {v}" for k, v in counts.items()) or "nothing"
        print(f"checked {checked}; {len(problems)} problem(s)")
    return 1 if problems else 0


def run_stats(args: argparse.Namespace) -> int:
    stats = dataset_stats(args.root, args.split)
    for path in plot_stats(stats, args.out):
        print(f"wrote {path}")
    return 0


def run_sheet(args: argparse.Namespace) -> int:
    from ..data.sheet import dataset_sheet
    from ..headmodel import HeadAssets, assets_from_model

    if args.assets:
        assets = HeadAssets.from_directory(args.assets)
    else:
        assets = assets_from_model(load_head_model(args.head_model))
    out = dataset_sheet(args.root, args.split, assets, args.out, count=args.count)
    print(f"wrote {out}")
    return 0
