"""``dad3d benchmark pose|now|stirling``: the paper's outside evaluations.

Each verb scores predictions that ``dad3d predict --for biwi|now|stirling``
wrote (or any method's, in the layout each protocol's own code reads) against
the dataset's native files: :mod:`dad3dheads.evaluations`. The parsers import
nothing heavy; each verb imports what it needs when it runs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from ._args import check_output_folder, float_in, int_at_least

#: ``evaluations.biwi_score.BIWI_PROTOCOLS`` (kept equal by a test; no numpy here)
BIWI_PROTOCOLS = ("protocol1", "raw")
#: ``evaluations.shape.REFINE_MODES``
REFINE_MODES = ("similarity", "rigid", "none")
#: ``evaluations.now.NOW_CHALLENGES``
NOW_CHALLENGES = ("multiview_neutral", "multiview_expressions", "multiview_occlusions", "selfie")

_crop = float_in(0.1, 10.0, "a radius factor")


def _common(p: Any) -> None:
    p.add_argument("--out", type=Path, help="write results.json, per_sample.csv and tables.md here")
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout")


def _shape_options(p: Any, refine: str, crop: float, what: str) -> None:
    p.add_argument(
        "--refine",
        choices=REFINE_MODES,
        default=refine,
        help=f"after the 7-landmark alignment: refine with scale (similarity), rigidly, or not "
        f"(default {refine}, {what})",
    )
    p.add_argument(
        "--crop-factor",
        type=_crop,
        default=crop,
        help=f"the face crop's radius factor (default {crop:g}, {what})",
    )
    p.add_argument(
        "--workers",
        type=int_at_least(1),
        default=min(4, os.cpu_count() or 1),
        help="processes, one scan at a time each (default: up to 4)",
    )


def register(verbs: Any) -> None:
    p = verbs.add_parser(
        "pose",
        help="head pose on BIWI: yaw / pitch / roll MAE (BIWI's convention), "
        "||I - R1 R2^T||_F and the angle",
        description="Scores the rotations dad3d predict --for biwi wrote against BIWI's "
        "ground truth: per-angle MAE in BIWI's convention (M = R F; frames beyond +-99 deg "
        "left out by protocol1), the paper's ||I - R_pred R_gt^T||_F and the angle between "
        "the rotations; overall and per sequence, and one CSV row per frame.",
    )
    p.add_argument("--dataset", choices=("biwi",), required=True, help="the dataset (biwi)")
    p.add_argument(
        "root", type=Path, help="the BIWI copy: hpdb/ (or a folder above it) or a pre-cropped .npz"
    )
    p.add_argument(
        "--predictions",
        type=Path,
        required=True,
        help="dad3d predict --for biwi's folder, or its biwi_predictions.json",
    )
    p.add_argument(
        "--protocol",
        choices=BIWI_PROTOCOLS,
        default="protocol1",
        help="protocol1: frames with a ground-truth angle beyond +-99 deg left out (default); "
        "raw: every frame",
    )
    p.add_argument(
        "--frames",
        type=Path,
        help="score only the frames this file lists, one a line: '<seq>/frame_<n>' or a path "
        "ending in <seq>/frame_<n>_rgb.png (for a .npz: npz/<index>); e.g. a published subset",
    )
    _common(p)
    p.set_defaults(func=run_pose)

    n = verbs.add_parser(
        "now",
        help="NoW face shape: scan-to-mesh distance after landmark + surface alignment (mm)",
        description="The NoW challenge's protocol: each scan cropped about the face, the "
        "predicted mesh aligned by its 7 landmarks (similarity) then refined on the scan, "
        "and the distance of every cropped scan vertex to the mesh surface; median, mean "
        "and std in mm overall, per condition and per view, and the cumulative error plot.",
    )
    n.add_argument("--dataset", type=Path, required=True, help="the NoW dataset folder")
    n.add_argument(
        "--predictions",
        type=Path,
        required=True,
        help="PRED/<subject>/<challenge>/<image>.obj|.ply with <image>.npy|.txt (7 landmarks)",
    )
    n.add_argument("--split", choices=("val", "test"), default="val", help="(default val)")
    n.add_argument("--image-list", type=Path, help="an image list instead of the split's")
    n.add_argument("--challenge", choices=NOW_CHALLENGES, help="score one challenge only")
    topo = n.add_mutually_exclusive_group()
    topo.add_argument(
        "--head-model",
        help="open, or npz:PATH: take missing landmark files from its 68-landmark embedding",
    )
    topo.add_argument("--assets", help="the authors' FLAME index files (FLAME's embedding)")
    _shape_options(n, "similarity", 1.4, "NoW's")
    _common(n)
    n.set_defaults(func=run_now)

    s = verbs.add_parser(
        "stirling",
        help="Stirling/ESRC (FG2018) face shape: scan-to-mesh distances after the 7-landmark "
        "alignment (mm)",
        description="The released FG2018 script's protocol (Feng et al.): each scan cropped "
        "about the face, the predicted mesh aligned by its 7 landmarks (--refine rigid adds "
        "the paper's rigid ICP), and the distances of the cropped scan vertices to the mesh "
        "surface; per quality (HQ / LQ) and view (frontal / side), the median, mean and std "
        "of the distances pooled over the images (the paper's table), and the mean and std "
        "of the per-image 3D-RMSE.",
    )
    s.add_argument("--dataset", type=Path, required=True, help="the Stirling/ESRC folder")
    s.add_argument(
        "--predictions",
        type=Path,
        required=True,
        help="PRED/<HQ|LQ>/<image>.obj|.ply with <image>.npy|.txt (7 landmarks)",
    )
    s.add_argument("--views", type=Path, help="lines '<image name> frontal|side'")
    _shape_options(s, "none", 1.2, "the released script's")
    _common(s)
    s.set_defaults(func=run_stirling)


def _finish(res: Any, args: argparse.Namespace) -> int:
    from ..evaluations import evaluation_summary, write_evaluation_report

    paths = write_evaluation_report(res, args.out) if args.out else []
    if args.json:
        print(json.dumps(res.to_json(), indent=2))
    else:
        print(evaluation_summary(res))
        for p in paths:
            print(f"wrote {p}")
    # why samples were not scored: the first reasons on stderr, not only in per_sample.csv
    for e in res.excluded[:3]:
        print(f"  not scored: {e.get('id')}: {e.get('reason')}", file=sys.stderr)
    if len(res.excluded) > 3:
        print(f"  ... and {len(res.excluded) - 3} more (per_sample.csv)", file=sys.stderr)
    if res.counts.get("scored", 1) == 0:
        print("error: no sample could be scored", file=sys.stderr)
        return 1
    return 0


def run_pose(args: argparse.Namespace) -> int:
    from ..evaluations import read_biwi, read_biwi_predictions, score_biwi

    if args.out is not None:
        check_output_folder(args.out)
    dataset = read_biwi(args.root)
    predictions = read_biwi_predictions(args.predictions)
    res = score_biwi(dataset, predictions, args.protocol, frames=args.frames)
    return _finish(res, args)


def _embedding(args: argparse.Namespace) -> Any:
    if not (args.head_model or args.assets):
        return None
    from ..headmodel import HeadAssets, assets_from_model, load_head_model

    if args.assets:
        assets = HeadAssets.from_directory(args.assets)
    else:
        assets = assets_from_model(load_head_model(args.head_model))
    return (assets.landmarks_68.face_index, assets.landmarks_68.barycentric)


def run_now(args: argparse.Namespace) -> int:
    from ..evaluations import NowLayout, read_image_list, score_now

    if args.out is not None:
        check_output_folder(args.out)
    layout = NowLayout.find(args.dataset)
    images = read_image_list(args.image_list or layout.image_list(args.split))
    if args.challenge:
        images = [im for im in images if im.challenge == args.challenge]
    res = score_now(
        layout.root,
        args.predictions,
        images=images,
        embedding=_embedding(args),
        refine=args.refine,
        crop_factor=args.crop_factor,
        workers=args.workers,
    )
    return _finish(res, args)


def run_stirling(args: argparse.Namespace) -> int:
    from ..evaluations import read_views, score_stirling

    if args.out is not None:
        check_output_folder(args.out)
    res = score_stirling(
        args.dataset,
        args.predictions,
        views=read_views(args.views) if args.views else None,
        refine=args.refine,
        crop_factor=args.crop_factor,
        workers=args.workers,
    )
    return _finish(res, args)
