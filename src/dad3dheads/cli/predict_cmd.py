"""``dad3d predict`` (images) and ``dad3d predict-dataset`` (a benchmark submission)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from ..data import SPLITS

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff")
_CKPT_HELP = (
    "a dad3d train checkpoint, or a shipped model by name: synthetic (trained on synthetic "
    "data only, free of 300-W's research-only terms); default: the shipped default model"
)
_FOCAL_HELP = (
    "the camera's focal length in pixels, when known: used to turn the head's rotation "
    "relative to its viewing ray into the camera frame (default: the model's estimate; "
    "the principal point is the image centre)"
)


def _focal(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of pixels, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def _zooms(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated zoom factors such as 0.9,1,1.1, got {text!r}"
        ) from None
    from ..train.module import ZOOM_RANGE, check_zooms

    try:
        return check_zooms(values)
    except ValueError:
        lo, hi = ZOOM_RANGE
        raise argparse.ArgumentTypeError(
            f"zoom factors must lie in [{lo:g}, {hi:g}], got {text!r}"
        ) from None


def _shift(text: str) -> float:
    from ..train.module import SHIFT_RANGE, diagonal_shifts

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number of crop pixels, got {text!r}"
        ) from None
    try:
        diagonal_shifts(value)
    except ValueError:
        lo, hi = SHIFT_RANGE
        raise argparse.ArgumentTypeError(f"must lie in [{lo:g}, {hi:g}], got {text!r}") from None
    return value


def _add_camera_and_flip(parser: Any) -> None:
    """``--focal``, ``--flip`` / ``--no-flip``, ``--zoom`` and ``--shift``, shared by
    predict and predict-dataset."""
    from ..train.module import DEFAULT_SHIFT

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
        help="heads in images: landmarks, mesh, pose (JSON + OBJ + overlay PNG per image)",
        description="Detect faces (RetinaFace), crop each head, run DAD-3DNet and write "
        "DIR/<stem>.json, DIR/<stem>_<k>.obj and DIR/<stem>_overlay.png. A picture "
        "without a face gets an empty 'heads' list.",
    )
    p.add_argument("inputs", nargs="+", type=Path, help="image files and/or folders")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--checkpoint", help=_CKPT_HELP)
    p.add_argument(
        "--bbox",
        action="append",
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
    p.add_argument("--batch-size", type=int, default=8, help="images per batch")
    p.add_argument("--score-threshold", type=float, default=0.8, help="detector confidence")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run_predict)

    q = sub.add_parser("predict-dataset", help="predict a dataset split: a benchmark submission")
    q.add_argument("--checkpoint", help=_CKPT_HELP)
    q.add_argument("--dataset", type=Path, required=True)
    q.add_argument("--split", choices=SPLITS, default="test")
    q.add_argument("--out", type=Path, required=True, help="sub.json or sub.npz")
    _add_camera_and_flip(q)
    q.add_argument(
        "--landmarks",
        choices=("fused", "mesh", "head"),
        default="fused",
        help="68_landmarks_2d from the mesh, the landmark head, or their mean (default)",
    )
    q.add_argument("--batch-size", type=int, default=32)
    q.set_defaults(func=run_predict_dataset)


def _parse_box(text: str) -> tuple[float, float, float, float]:
    try:
        x, y, w, h = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--bbox {text!r}: expected X,Y,W,H (four numbers)") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"--bbox {text!r}: width and height must be positive")
    return (x, y, w, h)


def collect_images(inputs: list[Path]) -> list[Path]:
    """Files as given, folders expanded to their images (sorted); missing paths are errors."""
    files: list[Path] = []
    for p in inputs:
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise ValueError(f"{p}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            files.extend(found)
        elif p.exists():
            files.append(p)
        else:
            raise ValueError(f"{p}: no such file or folder")
    return files


def read_image(path: Path) -> Any:
    """The photo as displayed (EXIF orientation applied, 16-bit converted by range)."""
    from ..data.images import load_rgb

    return load_rgb(path)


def _stems(files: list[Path]) -> list[str]:
    """Output stems, made unique when two inputs share a name."""
    seen: dict[str, int] = {}
    out = []
    for f in files:
        n = seen.get(f.stem, 0)
        seen[f.stem] = n + 1
        out.append(f.stem if n == 0 else f"{f.stem}-{n}")
    return out


def run_predict(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..inference import Predictor, RetinaFaceDetector
    from ..inference.outputs import write_prediction

    boxes = [_parse_box(b) for b in args.bbox] if args.bbox else None
    files = collect_images(args.inputs)
    detector = None if boxes else RetinaFaceDetector(score_threshold=args.score_threshold)
    predictor = Predictor.load(
        args.checkpoint,
        detector=detector,
        focal_length=args.focal,
        flip=args.flip,
        zooms=args.zoom,
        shift=args.shift,
    )
    stems = _stems(files)
    failed = 0
    bar = tqdm(total=len(files), unit="img", disable=args.no_progress, desc="predict")
    for start in range(0, len(files), args.batch_size):
        chunk = list(range(start, min(start + args.batch_size, len(files))))
        images, ok = [], []
        for i in chunk:
            try:
                images.append(read_image(files[i]))
                ok.append(i)
            except ValueError as exc:
                print(f"dad3d predict: error: {exc}", file=sys.stderr)
                failed += 1
        results = predictor.predict_many(
            images,
            [boxes] * len(images) if boxes else None,
            [str(files[i]) for i in ok],
            box_kind=args.box_type,
        )
        for i, image, res in zip(ok, images, results, strict=True):
            write_prediction(res, image, args.out, stems[i], predictor.faces)
            if not res.heads:
                print(f"{files[i]}: no face found (empty 'heads' written)", file=sys.stderr)
        bar.update(len(chunk))
    bar.close()
    print(
        f"wrote {len(files) - failed} predictions to {args.out}"
        + (f"; {failed} failed" if failed else "")
    )
    return 1 if failed else 0


def run_predict_dataset(args: argparse.Namespace) -> int:
    from ..inference.default_model import resolve_checkpoint
    from ..train.predict import load_checkpoint, predict_dataset, write_submission

    module = load_checkpoint(resolve_checkpoint(args.checkpoint))
    sub = predict_dataset(
        module,
        args.dataset,
        args.split,
        args.batch_size,
        focal=args.focal,
        flip=args.flip,
        landmarks=args.landmarks,
        zooms=args.zoom,
        shift=args.shift,
    )
    write_submission(sub, args.out)
    print(f"wrote {args.out} ({len(sub)} predictions)")
    return 0
