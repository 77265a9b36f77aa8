"""``dad3d dataset check|stats``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..defaults import SPLITS
from ..errors import InputError
from ._args import (
    add_aflw_split,
    add_landmark_protocol,
    add_score_threshold,
    check_output_file,
    int_at_least,
)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "dataset",
        help="DAD-3DHeads-format datasets: check, attribute statistics, contact sheet, "
        "real-photo landmark import",
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True
    c = verbs.add_parser(
        "check",
        help="report every problem, each with its file; exit 1 if any",
        description="ROOT may be the folder holding DAD-3DHeadsDataset or that folder itself.",
    )
    c.add_argument("root", type=Path, help="ROOT, or its DAD-3DHeadsDataset folder")
    c.add_argument(
        "--split",
        choices=SPLITS,
        action="append",
        help="(repeatable) a split named here whose file is missing is a problem; default: "
        "every split whose file exists, the absent ones named in the output (no split file "
        "at all is a problem)",
    )
    c.add_argument("--head-model", help="open, flame:PATH or npz:PATH: check vertex counts")
    c.add_argument("--json", action="store_true", help="machine-readable report")
    c.set_defaults(func=run_check)
    s = verbs.add_parser("stats", help="attribute histograms (PNG) and counts (JSON)")
    s.add_argument("root", type=Path, help="ROOT, or its DAD-3DHeadsDataset folder")
    s.add_argument("--out", type=Path, required=True, help="output folder")
    s.add_argument("--split", choices=SPLITS, action="append", help="(repeatable; default: all)")
    s.set_defaults(func=run_stats)
    sh = verbs.add_parser(
        "sheet",
        help="contact sheet: images with projected 68 landmarks, head box, pose, attributes",
    )
    sh.add_argument("root", type=Path, help="ROOT, or its DAD-3DHeadsDataset folder")
    sh.add_argument("--out", type=Path, required=True, help="PNG file")
    sh.add_argument("--split", choices=SPLITS, default="train", help="(default: train)")
    sh.add_argument(
        "--count",
        type=int_at_least(1),
        default=16,
        help="images on the sheet, the split's first ones (default 16)",
    )
    sh.add_argument(
        "--head-model",
        default="open",
        help="open (default), flame:PATH or npz:PATH: its 68-landmark embedding is used",
    )
    sh.add_argument(
        "--assets",
        help="the authors' index files, for FLAME annotations (instead of --head-model)",
    )
    sh.set_defaults(func=run_sheet)
    im = verbs.add_parser(
        "import-landmarks",
        help="a real-photo 68-landmark set (JSON, iBUG .pts, AFLW2000-3D) as one JSON with "
        "the face detector's box of every face, for training and benchmarks",
        description="Runs the face detector (RetinaFace, as dad3d predict) on every image and "
        "keeps the box of the annotated face (the detection that overlaps its landmarks' face "
        "box most, IoU >= 0.3; for faces with only some points, the detection holding most of "
        "them). A face the detector misses gets the box its landmarks give (box_source: "
        "landmarks); one with only some points, whose box is not the face's, gets the median "
        "detected box of the set relative to the image size (box_source: median; AFLW's crops "
        "all frame the face alike). Misses are counted. Images are referenced by absolute path.",
    )
    add_landmark_protocol(im)
    add_aflw_split(im, "import")
    im.add_argument(
        "--gt", type=Path, required=True, help="a JSON file, or a folder of .pts / .mat"
    )
    im.add_argument("--images", type=Path, help="the images' folder when not beside the files")
    im.add_argument("--out", type=Path, required=True, help="the JSON file to write")
    add_score_threshold(im)
    im.add_argument("--no-progress", action="store_true", help="no progress bar")
    im.set_defaults(func=run_import_landmarks)


def run_check(args: argparse.Namespace) -> int:
    from ..data.check import check_dataset_report
    from ..headmodel import load_head_model

    num_vertices = load_head_model(args.head_model).num_vertices if args.head_model else None
    report = check_dataset_report(args.root, args.split, num_vertices)
    problems, counts = report.problems, report.samples
    if args.json:
        out = {"samples": counts, "problems": [vars(p) for p in problems]}
        print(json.dumps({**out, "absent_splits": report.absent}, indent=2))
    else:
        for p in problems:
            print(p)
        if report.absent:
            names = ", ".join(f"{s} ({path})" for s, path in report.absent.items())
            print(f"not found (not checked): {names}")
        checked = ", ".join(f"{k}: {v}" for k, v in counts.items()) or "nothing"
        print(f"checked {checked}; {len(problems)} problem(s)")
    return 1 if problems else 0


def run_stats(args: argparse.Namespace) -> int:
    from ..data import dataset_stats, plot_stats

    stats = dataset_stats(args.root, args.split)
    for path in plot_stats(stats, args.out):
        print(f"wrote {path}")
    return 0


def run_sheet(args: argparse.Namespace) -> int:
    from ..headmodel import HeadAssets, assets_from_model, load_head_model
    from ..render.dataset_sheet import dataset_sheet

    if args.assets:
        assets = HeadAssets.from_directory(args.assets)
    else:
        assets = assets_from_model(load_head_model(args.head_model))
    out = dataset_sheet(args.root, args.split, assets, args.out, count=args.count)
    print(f"wrote {out}")
    return 0


def run_import_landmarks(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from ..data.boxes import landmarks_to_face_box
    from ..data.images import load_rgb
    from ..data.landmarks2d import load_landmark_dataset, sample_to_json
    from ..inference.detector import RetinaFaceDetector, match_face
    from ..io import atomic_write_json

    if args.out.exists() and args.out.resolve() == args.gt.resolve():
        raise InputError(f"{args.out}: would overwrite the ground truth it reads")
    check_output_file(args.out, (".json",))
    samples = load_landmark_dataset(args.protocol, args.gt, args.images, args.split)
    detector = RetinaFaceDetector(score_threshold=args.score_threshold)
    missed = []
    relative = []  # detected boxes over the image size, for the partial faces missed
    for s in tqdm(samples, desc="detect", unit="img", disable=True if args.no_progress else None):
        # the stored pixels: the landmarks' coordinates are in them (no EXIF turn)
        image = load_rgb(s.image, exif_orientation=False)
        H, W = image.shape[:2]
        det = match_face(detector(image), s.landmarks, visible=s.visible)
        if det is None:
            missed.append((s, W, H))
            s.face_box, s.box_source = landmarks_to_face_box(s.landmarks), "landmarks"
        else:
            s.face_box, s.box_source = det.bbox, "detector"
            relative.append(np.asarray(det.bbox) / [W, H, W, H])
    partial = [(s, W, H) for s, W, H in missed if s.visible is not None and not s.visible.all()]
    if partial:
        if not relative:
            raise InputError(f"{args.gt}: no face was detected, so partial faces get no box")
        median = np.median(np.asarray(relative), axis=0)
        for s, W, H in partial:
            s.face_box = tuple(float(v) for v in median * [W, H, W, H])
            s.box_source = "median"
    missed_n = len(missed)
    atomic_write_json(args.out, [sample_to_json(s) for s in samples])
    print(
        f"wrote {args.out}: {len(samples)} faces, {len(samples) - missed_n} detected, "
        f"{missed_n} missed ({missed_n - len(partial)} boxes from their landmarks, "
        f"{len(partial)} the median detected box)"
    )
    return 0
