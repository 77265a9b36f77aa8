"""``dad3d predict`` (images) and ``dad3d predict-dataset`` (a benchmark submission)."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any

from ..defaults import DEFAULT_SHIFT, LANDMARK_SOURCES, SHIFT_RANGE, SPLITS, ZOOM_RANGE
from ..errors import InputError
from ._args import (
    add_jaw_choice,
    add_score_threshold,
    check_output_file,
    check_output_folder,
    float_in,
    int_at_least,
)
from ._backend_args import (
    add_backend_arguments,
    add_backend_choice,
    backend_choice,
    backend_settings,
    checkpoint_for,
    refuse_backend_flags,
)
from .predict_video import add_video_arguments, is_video, run_videos

log = logging.getLogger(__name__)

_CKPT_HELP = (
    "a dad3d train checkpoint, or a shipped model by name: synthetic (trained on synthetic "
    "data only, free of 300-W's research-only terms), fast (96 px, what --fast runs); "
    "default: the shipped default model"
)
#: the focal lengths ``--focal`` accepts, pixels: from a fisheye on a thumbnail to a
#: long lens on a gigapixel scan
FOCAL_RANGE = (10.0, 1e6)
_FOCAL_HELP = (
    "the camera's focal length in pixels, when known: used to turn the head's rotation "
    "relative to its viewing ray into the camera frame (default: the model's estimate; "
    f"the principal point is the image centre; {FOCAL_RANGE[0]:g} to {FOCAL_RANGE[1]:g})"
)

_focal = float_in(*FOCAL_RANGE, "a number of pixels")
_shift = float_in(*SHIFT_RANGE, "a number of crop pixels")


def _zooms(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated zoom factors such as 0.9,1,1.1, got {text!r}"
        ) from None
    lo, hi = ZOOM_RANGE
    if not all(lo <= z <= hi for z in values):
        raise argparse.ArgumentTypeError(f"zoom factors must lie in [{lo:g}, {hi:g}], got {text!r}")
    return values


def _add_camera_and_flip(parser: Any) -> None:
    """``--focal``, ``--flip`` / ``--no-flip``, ``--zoom`` and ``--shift``, shared by
    predict and predict-dataset."""
    parser.add_argument("--focal", type=_focal, metavar="PX", help=_FOCAL_HELP)
    parser.add_argument(
        "--flip",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="average each head with its mirror image (default; --no-flip halves the network time)",
    )
    parser.add_argument(
        "--zoom",
        type=_zooms,
        default=(1.0,),
        metavar="Z[,Z...]",
        help="test-time zooms of each crop about its centre, averaged (e.g. 0.9,1,1.1: "
        "three times the network time; default 1, one scale)",
    )
    parser.add_argument(
        "--shift",
        type=_shift,
        default=DEFAULT_SHIFT,
        metavar="PX",
        help="test-time shifts: also run each crop shifted by (+-PX, +-PX) crop pixels and "
        f"average the five views (default {DEFAULT_SHIFT:g}; 0: one view, a fifth of the "
        "network time)",
    )


def _add_ray(parser: Any) -> None:
    parser.add_argument(
        "--ray",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help="run on a Ray cluster (the [scale] extra): 'local' (the default when the flag "
        "is given alone) starts one on this machine; else the cluster's address (auto, "
        "HOST:6379, ray://HOST:10001). Each worker loads the model once and writes its "
        "results; a run started again skips what is already written (docs/scale.md)",
    )
    parser.add_argument(
        "--ray-workers",
        type=int_at_least(1),
        default=2,
        metavar="N",
        help="with --ray: the number of workers, one CPU each (default 2)",
    )


def register(sub: Any) -> None:
    p = sub.add_parser(
        "predict",
        help="heads in images and videos: landmarks, mesh, pose (JSON + OBJ + overlay PNG "
        "per image; JSON Lines + overlay MP4 per video, heads tracked)",
        description="Detect faces (RetinaFace), crop each head, run DAD-3DNet and write "
        "DIR/NAME.json, DIR/NAME_<k>.obj (one mesh per head) and DIR/NAME_overlay.png per "
        "image. NAME is the image's stem (photo.jpg: photo) unless two inputs share a stem; "
        "then it is the file name (photo.jpg, photo.png), or, for files of the same name in "
        "different folders, the path under their common folder with / as __. Nothing is "
        "written over another input's result. A picture without a face gets an empty "
        "'heads' list; an image that cannot be read is reported and the others go on "
        "(exit status 1).",
    )
    p.add_argument("inputs", nargs="+", type=Path, help="image files and/or folders, video files")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--checkpoint", help=_CKPT_HELP)
    p.add_argument(
        "--bbox",
        action="append",
        type=_parse_box,
        metavar="X,Y,W,H",
        help="face box(es) in pixels: skip detection (repeat for several faces)",
    )
    p.add_argument(
        "--box-type",
        choices=("face", "head"),
        default="face",
        help="--bbox is a face box (as a detector gives; default) or a dataset-style head box",
    )
    _add_camera_and_flip(p)
    add_jaw_choice(p)
    add_backend_arguments(p)
    p.add_argument(
        "--batch-size", type=int_at_least(1), default=8, help="images per batch (default 8)"
    )
    add_score_threshold(p)
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.add_argument(
        "--for",
        dest="benchmark_for",
        choices=("now", "stirling", "biwi"),
        help="INPUT is that dataset's folder (NoW: NoW_Dataset/ or its final_release_version/; "
        "BIWI: or its pre-cropped .npz): predict every image and write what dad3d benchmark "
        "now|stirling|pose reads (docs/evaluations.md)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_ray(p)
    add_video_arguments(p)
    p.set_defaults(func=run_predict)

    q = sub.add_parser(
        "predict-dataset",
        help="predict a dataset split: a benchmark submission",
        description="Run DAD-3DNet on every sample of a split, cropped by the dataset's head "
        "box as the benchmark's reference does, and write the submission the benchmark "
        "scores (dad3d benchmark score). An image that cannot be read stops it, naming the "
        "file: a submission is never written with samples left out.",
    )
    q.add_argument("--checkpoint", help=_CKPT_HELP)
    q.add_argument(
        "--dataset", type=Path, required=True, help="ROOT, or its DAD-3DHeadsDataset folder"
    )
    q.add_argument("--split", choices=SPLITS, default="test", help="(default: test)")
    q.add_argument("--out", type=Path, required=True, help="sub.json or sub.npz")
    _add_camera_and_flip(q)
    q.add_argument(
        "--landmarks",
        choices=LANDMARK_SOURCES,
        default="fused",
        help="68_landmarks_2d from the mesh, the landmark head, or their mean (default)",
    )
    add_backend_choice(q, default="torch")
    q.add_argument(
        "--batch-size", type=int_at_least(1), default=32, help="crops per batch (default 32)"
    )
    q.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_ray(q)
    q.set_defaults(func=run_predict_dataset)


def _parse_box(text: str) -> tuple[float, float, float, float]:
    try:
        x, y, w, h = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected X,Y,W,H (four numbers, pixels), got {text!r}"
        ) from None
    if not all(math.isfinite(v) for v in (x, y, w, h)):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"width and height must be positive, got {text!r}")
    return (x, y, w, h)


def run_predict(args: argparse.Namespace) -> int:
    if args.benchmark_for and args.ray:
        raise InputError("--ray and --for: predict a benchmark's folder without --ray")
    if args.benchmark_for:
        from .predict_for import run_predict_for

        refuse_backend_flags(args, f"predict --for {args.benchmark_for}")
        return run_predict_for(args)
    from tqdm import tqdm

    from ..inference import resolve_checkpoint
    from ..inference.batch import output_names, predict_files
    from ..io import collect_images
    from ..scale import PredictorSpec

    files = collect_images(args.inputs)
    check_output_folder(args.out)
    names = output_names(files)
    videos = [(f, n) for f, n in zip(files, names, strict=True) if is_video(f)]
    stills = [i for i, f in enumerate(files) if not is_video(f)]
    boxes = args.bbox
    spec = PredictorSpec(
        # a file, not a preset's name: the settings are the flags' (--fast among them)
        str(resolve_checkpoint(checkpoint_for(args))),
        {
            "focal_length": args.focal,
            "jaw": args.jaw,
            # the command owns its process: torch on one thread (Predictor's docstring),
            # the network on the CPU (the same results on every machine)
            "torch_threads": 1,
            "device": "cpu",
            **backend_settings(args),
        },
        None if boxes else args.score_threshold,
    )
    if args.ray:
        if videos:
            raise InputError(f"{videos[0][0]}: a video; --ray predicts photos (omit --ray)")
        return _predict_on_ray(args, spec, files, names)
    predictor = spec.build()
    written: list[dict[str, Any]] = []
    failed: list[dict[str, str]] = []
    bar = tqdm(
        total=len(stills),
        unit="img",
        disable=True if args.no_progress or not stills else None,
        desc="predict",
    )

    def say(text: str) -> None:
        # above the progress bar, on stderr, never cut into it
        tqdm.write(text, file=sys.stderr)

    for r in predict_files(
        predictor,
        [files[i] for i in stills],
        args.out,
        [names[i] for i in stills],
        boxes=boxes,
        box_kind=args.box_type,
        batch_size=args.batch_size,
    ):
        if r.prediction is None:
            say(f"dad3d predict: error: {r.error}")
            failed.append({"input": str(r.path), "error": str(r.error)})
        else:
            heads = len(r.prediction.heads)
            written.append(
                {"input": str(r.path), "heads": heads, "files": [str(p) for p in r.files]}
            )
            if not heads:
                say(f"{r.path}: no face found (empty 'heads' written)")
        bar.update(1)
    bar.close()
    if videos:  # cli/predict_video.py: tracked, smoothed, one JSON line per frame
        done, bad = run_videos(args, predictor, videos, say)
        written.extend(done)
        failed.extend(bad)
    return _summary(args, files, names, written, failed)


def _summary(
    args: argparse.Namespace,
    files: list[Path],
    names: list[str],
    written: list[dict[str, Any]],
    failed: list[dict[str, str]],
    skipped: list[str] | None = None,
) -> int:
    """What a run wrote, on stdout (JSON with ``--json``); the exit status. ``skipped``:
    the inputs a resumed ``--ray`` run found already written."""
    if args.json:
        done: dict[str, Any] = {"out": str(args.out), "written": written}
        if skipped is not None:
            done["skipped"] = skipped
        print(json.dumps({**done, "failed": failed}, indent=2))
    else:
        renamed = [(f, n) for f, n in zip(files, names, strict=True) if n != f.stem]
        for f, n in renamed:
            print(f"{f} -> {args.out / n}.json (its stem is shared by another input)")
        print(
            f"wrote {len(written)} predictions to {args.out}"
            + (f"; {len(skipped)} already there" if skipped else "")
            + (f"; {len(failed)} failed" if failed else "")
        )
    return 1 if failed else 0


def _predict_on_ray(
    args: argparse.Namespace, spec: Any, files: list[Path], names: list[str]
) -> int:
    from ..scale import predict_ray

    report = predict_ray(
        args.inputs,
        args.out,
        spec,
        address=args.ray,
        workers=args.ray_workers,
        batch_size=args.batch_size,
        boxes=args.bbox,
        box_kind=args.box_type,
        progress=not args.no_progress,
    )
    for f in report.failed:
        print(f"dad3d predict: error: {f['error']}", file=sys.stderr)
    return _summary(args, files, names, report.written, report.failed, report.skipped)


def run_predict_dataset(args: argparse.Namespace) -> int:
    from ..inference.dataset import predict_dataset, write_submission
    from ..inference.default_model import resolve_checkpoint
    from ..model.checkpoint import load_model

    check_output_file(args.out, (".json", ".npz"))
    if args.ray:
        from ..scale import predict_dataset_ray

        sub = predict_dataset_ray(
            args.checkpoint,
            args.dataset,
            args.split,
            args.out,
            address=args.ray,
            workers=args.ray_workers,
            batch_size=args.batch_size,
            progress=not args.no_progress,
            focal=args.focal,
            flip=args.flip,
            landmarks=args.landmarks,
            zooms=args.zoom,
            shift=args.shift,
            **backend_choice(args),
        )
        print(f"wrote {args.out} ({len(sub)} predictions)")
        return 0
    model = load_model(resolve_checkpoint(args.checkpoint))
    choice = backend_choice(args)
    network = None
    if choice.get("backend") == "onnx":
        from ..inference.onnx_backend import OnnxNetwork

        network = OnnxNetwork.for_model(model, choice.get("onnx"))
    sub = predict_dataset(
        model,
        args.dataset,
        args.split,
        args.batch_size,
        focal=args.focal,
        flip=args.flip,
        landmarks=args.landmarks,
        zooms=args.zoom,
        shift=args.shift,
        progress=not args.no_progress,
        network=network,
    )
    write_submission(sub, args.out)
    print(f"wrote {args.out} ({len(sub)} predictions)")
    return 0
