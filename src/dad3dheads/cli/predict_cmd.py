"""``dad3d predict`` (images) and ``dad3d predict-dataset`` (a benchmark submission)."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from ..defaults import DEFAULT_SHIFT, LANDMARK_SOURCES, SHIFT_RANGE, SPLITS, ZOOM_RANGE
from ..errors import InputError
from ..io import shown_path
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

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff")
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
        help="INPUT is that dataset's folder (BIWI: or its pre-cropped .npz): predict every "
        "image and write what dad3d benchmark now|stirling|pose reads (cli/predict_for.py)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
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


def collect_images(inputs: list[Path]) -> list[Path]:
    """Files as given, folders expanded to their images (sorted); missing paths are errors.
    A file named twice (directly or through its folder) is predicted once."""
    files: list[Path] = []
    for p in inputs:
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise InputError(f"{p}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            files.extend(found)
        elif p.exists():
            files.append(p)
        else:
            raise InputError(f"{p}: no such file or folder")
    seen: set[Path] = set()
    unique = []
    for f in files:
        key = f.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(f)
    return unique


def read_image(path: Path) -> Any:
    """The photo as displayed (EXIF orientation applied, 16-bit converted by range)."""
    from ..data.images import load_rgb

    return load_rgb(path)


#: how far a given --bbox may reach beyond its image, in image sizes
BOX_RANGE = 2.0


def check_boxes_in_image(
    boxes: list[tuple[float, float, float, float]], width: int, height: int, path: Path
) -> None:
    """Each ``--bbox`` must overlap the image and stay within :data:`BOX_RANGE` image
    sizes of it (a box a million pixels wide is a typo, and would be drawn as one)."""
    S = float(max(width, height))
    for x, y, w, h in boxes:
        overlaps = x < width and y < height and x + w > 0 and y + h > 0
        near = min(x, y) >= -BOX_RANGE * S and max(x + w, y + h) <= (BOX_RANGE + 1) * S
        if not (overlaps and near):
            raise InputError(
                f"{path}: --bbox {x:g},{y:g},{w:g},{h:g} does not lie on the {width}x{height} "
                f"image (it must overlap it and reach at most {BOX_RANGE:g} image sizes beyond)"
            )


def output_names(files: list[Path]) -> list[str]:
    """Each input's output name, unique within the run (ignoring case): its stem when no
    other input has that stem, else its file name with the extension, else (same file name
    in several folders) its path under the inputs' common folder with ``/`` as ``__``; a
    name still taken by an earlier input gets ``-2``, ``-3``, ..."""
    stems = Counter(f.stem.lower() for f in files)
    names = [f.stem if stems[f.stem.lower()] == 1 else f.name for f in files]
    counts = Counter(n.lower() for n in names)
    if len(counts) < len(names):
        resolved = [f.resolve() for f in files]
        root = Path(os.path.commonpath([r.parent for r in resolved]))
        for i, name in enumerate(names):
            if counts[name.lower()] > 1:
                names[i] = "__".join(resolved[i].relative_to(root).parts)
    # unique by construction: a path-made name may be another input's own name (x/b.jpg
    # and an input x__b.jpg), and file systems may ignore case: number the later ones
    taken: set[str] = set()
    for i, name in enumerate(names):
        cand, k = name, 2
        while cand.lower() in taken:
            cand, k = f"{name}-{k}", k + 1
        taken.add(cand.lower())
        names[i] = cand
    return names


def run_predict(args: argparse.Namespace) -> int:
    if args.benchmark_for:
        from .predict_for import run_predict_for

        refuse_backend_flags(args, f"predict --for {args.benchmark_for}")
        return run_predict_for(args)
    from tqdm import tqdm

    from ..inference import Predictor, RetinaFaceDetector
    from ..inference.outputs import write_prediction

    files = collect_images(args.inputs)
    check_output_folder(args.out)
    names = output_names(files)
    videos = [(f, n) for f, n in zip(files, names, strict=True) if is_video(f)]
    stills = [i for i, f in enumerate(files) if not is_video(f)]
    boxes = args.bbox
    detector = None if boxes else RetinaFaceDetector(score_threshold=args.score_threshold)
    predictor = Predictor.load(
        checkpoint_for(args),
        detector=detector,
        focal_length=args.focal,
        jaw=args.jaw,
        **backend_settings(args),
    )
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

    for start in range(0, len(stills), args.batch_size):
        chunk = stills[start : start + args.batch_size]
        images, ok = [], []
        for i in chunk:
            try:
                image = read_image(files[i])
                if boxes:
                    check_boxes_in_image(boxes, image.shape[1], image.shape[0], files[i])
                images.append(image)
                ok.append(i)
            except ValueError as exc:
                say(f"dad3d predict: error: {exc}")
                failed.append({"input": str(files[i]), "error": str(exc)})
        results = predictor.predict_many(
            images,
            [boxes] * len(images) if boxes else None,
            [shown_path(files[i]) for i in ok],
            box_kind=args.box_type,
        )
        for i, image, res in zip(ok, images, results, strict=True):
            paths = write_prediction(res, image, args.out, names[i], predictor.faces)
            written.append(
                {"input": str(files[i]), "heads": len(res.heads), "files": [str(p) for p in paths]}
            )
            if not res.heads:
                say(f"{files[i]}: no face found (empty 'heads' written)")
        bar.update(len(chunk))
    bar.close()
    if videos:  # cli/predict_video.py: tracked, smoothed, one JSON line per frame
        done, bad = run_videos(args, predictor, videos, say)
        written.extend(done)
        failed.extend(bad)
    if args.json:
        print(json.dumps({"out": str(args.out), "written": written, "failed": failed}, indent=2))
    else:
        renamed = [(f, n) for f, n in zip(files, names, strict=True) if n != f.stem]
        for f, n in renamed:
            print(f"{f} -> {args.out / n}.json (its stem is shared by another input)")
        print(
            f"wrote {len(written)} predictions to {args.out}"
            + (f"; {len(failed)} failed" if failed else "")
        )
    return 1 if failed else 0


def run_predict_dataset(args: argparse.Namespace) -> int:
    from ..inference.dataset import predict_dataset, write_submission
    from ..inference.default_model import resolve_checkpoint
    from ..model.checkpoint import load_model

    check_output_file(args.out, (".json", ".npz"))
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
