"""``dad3d benchmark make-gt|score|convert``; ``landmarks``, ``pose``, ``now`` and ``stirling``."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

from ..defaults import SPLITS
from ..errors import InputError
from ._args import check_output_file, check_output_folder, int_at_least


def register(sub: Any) -> None:
    p = sub.add_parser("benchmark", help="the DAD-3DHeads benchmark: GT files and scoring")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True
    g = verbs.add_parser("make-gt", help="the published GT-file format from a dataset folder")
    g.add_argument(
        "--dataset", type=Path, required=True, help="ROOT, or its DAD-3DHeadsDataset folder"
    )
    g.add_argument("--split", choices=SPLITS, required=True, help="the split to write")
    g.add_argument("--out", type=Path, required=True, help=".json (published form) or .npz")
    g.add_argument(
        "--with-attributes",
        action="store_true",
        help="also store each sample's attributes (for per-attribute tables)",
    )
    g.set_defaults(func=run_make_gt)
    s = verbs.add_parser(
        "score",
        help="score a submission: NME, Z_n, Chamfer, pose error, overall / subsets / attributes",
        description="Scores exactly like the published benchmark by default (its Z_n pairing, "
        "squared one-sided Chamfer, frontal contour, R_gt from the flipped model-view). "
        "Missing and malformed predictions are listed, never skipped silently.",
    )
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--gt", type=Path, help="GT file (.json or .npz)")
    src.add_argument("--dataset", type=Path, help="dataset ROOT (with --split)")
    s.add_argument("--split", choices=SPLITS, default="test", help="with --dataset (default: test)")
    s.add_argument("--submission", type=Path, required=True, help=".json or .npz")
    topo = s.add_mutually_exclusive_group(required=True)
    topo.add_argument("--assets", help="the authors' FLAME index files")
    topo.add_argument("--head-model", help="open, or npz:PATH carrying its own vertex sets")
    s.add_argument("--out", type=Path, help="write results.json, per_sample.csv, tables.md, plots")
    s.add_argument(
        "--json",
        action="store_true",
        help="print the results (overall, subsets, attributes, counts) as JSON on stdout, "
        "instead of the summary",
    )
    s.add_argument(
        "--zn-mode",
        choices=["official", "knn", "both"],
        default="official",
        help="Z_n pairing: official (the released code's, default), knn (the paper's text) or both",
    )
    s.add_argument("--n", type=int_at_least(1), default=5, help="the n of Z_n (default 5)")
    s.add_argument(
        "--strict",
        action="store_true",
        help="a missing or malformed prediction, or one for an id not in the GT, is an error",
    )
    s.add_argument(
        "--workers",
        type=int_at_least(1),
        default=min(4, os.cpu_count() or 1),
        help="processes for the metrics (default: up to 4)",
    )
    s.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar (there is none either when stderr is not a terminal)",
    )
    s.set_defaults(func=run_score)
    c = verbs.add_parser("convert", help="convert a JSON submission or GT file to the compact .npz")
    c.add_argument("src", type=Path, help="the JSON file to read")
    c.add_argument("dst", type=Path, help="the .npz file to write")
    c.add_argument(
        "--kind",
        choices=["submission", "gt"],
        default="submission",
        help="what SRC holds (default: submission)",
    )
    c.set_defaults(func=run_convert)
    from . import evaluations_cmd, landmarks_cmd

    landmarks_cmd.register(verbs)
    evaluations_cmd.register(verbs)


def run_make_gt(args: argparse.Namespace) -> int:
    from ..benchmark import make_ground_truth, save_ground_truth_npz
    from ..io import atomic_write_json

    check_output_file(args.out, (".json", ".npz"))
    entries = make_ground_truth(args.dataset, args.split, args.with_attributes)
    if args.out.suffix == ".npz":
        from ..benchmark.io import ground_truth_from_entries

        save_ground_truth_npz(ground_truth_from_entries(entries, args.dataset), args.out)
    else:
        atomic_write_json(args.out, entries)
    print(f"wrote {args.out} ({len(entries)} entries)")
    return 0


def _topology(args: argparse.Namespace) -> Any:
    from ..benchmark import Topology
    from ..headmodel import HeadAssets, assets_from_model, load_head_model

    if args.assets:
        return Topology.from_assets(HeadAssets.from_directory(args.assets), "flame")
    data = load_head_model(args.head_model)
    return Topology.from_assets(assets_from_model(data), data.name)


def run_score(args: argparse.Namespace) -> int:
    from ..benchmark import load_ground_truth, load_submission, score
    from ..benchmark.report import summary, write_report

    if args.out is not None:
        check_output_folder(args.out)
    topo = _topology(args)
    if args.gt:
        gt = load_ground_truth(args.gt)
    else:
        from ..benchmark import make_ground_truth
        from ..benchmark.io import ground_truth_from_entries

        entries = make_ground_truth(args.dataset, args.split, with_attributes=True)
        gt = ground_truth_from_entries(entries, args.dataset)
    sub = load_submission(args.submission)
    modes = ["official", "knn"] if args.zn_mode == "both" else [args.zn_mode]
    results = [
        score(
            gt,
            sub,
            topo,
            zn_mode=m,
            n=args.n,
            strict=args.strict,
            zn_curve=args.out is not None,
            workers=args.workers,
            source=str(args.submission),
            progress=not args.no_progress,
        )
        for m in modes
    ]
    res = results[0]
    if len(results) == 2:
        key = f"z{args.n}_accuracy"
        res.overall[f"{key}_knn"] = results[1].overall[key]
        res.counts[f"{key}_knn"] = results[1].counts[key]
        for name in res.subsets:
            res.subsets[name][f"{key}_knn"] = results[1].subsets[name][key]
        for attr, values in res.attributes.items():
            for value in values:
                values[value][f"{key}_knn"] = results[1].attributes[attr][value][key]
        for r, r2 in zip(res.per_sample, results[1].per_sample, strict=True):
            r[f"{key}_knn"] = r2[key]
        res.settings["zn_mode"] = "official (knn alongside)"
    paths = write_report(res, args.out) if args.out else []
    if args.json:
        print(json.dumps(res.to_json(), indent=2))
    else:
        print(summary(res))
        for p in paths:
            print(f"wrote {p}")
    return 0


def run_convert(args: argparse.Namespace) -> int:
    from ..benchmark import (
        load_ground_truth,
        load_submission,
        save_ground_truth_npz,
        save_submission_npz,
    )

    if args.dst.suffix.lower() != ".npz":  # numpy would add .npz to any other name
        raise InputError(f"{args.dst}: the converted file must end in .npz")
    check_output_file(args.dst, (".npz",))
    if args.kind == "gt":
        save_ground_truth_npz(load_ground_truth(args.src), args.dst)
    else:
        save_submission_npz(load_submission(args.src), args.dst)
    print(f"wrote {args.dst}")
    return 0
