"""What the fast path costs in accuracy: ``dad3d predict``'s default against ``--fast`` on real
photos with 68-point ground truth (issue 28).

Usage: python benchmarks/fast_path_accuracy.py --gt REAL_FACES/val/annotations.json
                                               [--checkpoint CKPT] [--onnx FILE] [--limit N]
                                               [--upscale F] [--fast-checkpoint CKPT]

Runs every face through four settings of the same model, each a ``Predictor`` as
``dad3d predict`` builds it:

* ``before``: the default until issue 37: torch on its own threads, mirror averaging (2
  passes), detection at full size (up to 2048 px); the others are compared with it;
* ``default``: ``Predictor``'s defaults now (mirror, ONNX, one thread, detection at 512 px);
* ``onnx, one pass``: the ONNX backend, no mirror, full-size detection;
* ``one pass, detect 256``: torch, no mirror, detection on a copy of at most 256 x 256 px;
* ``fast``: the fast path's settings (ONNX, one pass, detection at 256 px) on this model;

and a fifth, ``--fast`` itself: those settings on the fast path's own network (the
shipped ``fast`` model, or ``--fast-checkpoint``; ``--fast-checkpoint none`` leaves it out).

and prints, per setting: faces found, 68-point and inner-51 NME (percent of the ground
truth's ``sqrt(w h)``, as ``dad3d benchmark landmarks``), the mean pose difference from
``before`` (degrees), and, for the default's and the fast path's detection sizes, how the
detector's face box moves against the full-size box of the same face (IoU, centre shift
and size change relative to the box's side). ``--upscale F`` enlarges every photo F
times first (bicubic; the ground truth scaled with it), to see the detection sizes on
photos larger than the set's (at most 320 px, detected as they are at 512 px): the copies
are then reduced. The photos are
research-only (300-W): read them where they lie, never copy them into the repository.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np


def _box_change(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float]:
    """IoU of two ``[x, y, w, h]`` boxes, the centre shift and the size change of ``b``
    against ``a``, both over ``sqrt(w h)`` of ``a``."""
    from dad3dheads.data.boxes import box_iou

    side = float(np.sqrt(a[2] * a[3]))
    ca = np.array([a[0] + a[2] / 2, a[1] + a[3] / 2])
    cb = np.array([b[0] + b[2] / 2, b[1] + b[3] / 2])
    size = float(np.sqrt(b[2] * b[3])) / side - 1.0
    return box_iou(a, b), float(np.linalg.norm(cb - ca)) / side, size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gt", type=Path, required=True, help="annotations.json (generic protocol)")
    ap.add_argument("--checkpoint", help="default: the shipped default model")
    ap.add_argument("--onnx", type=Path, help="the checkpoint's .onnx (default: the cache's)")
    ap.add_argument("--limit", type=int, help="only the first N faces")
    ap.add_argument("--batch", type=int, default=16, help="images per predict_many call")
    ap.add_argument("--upscale", type=float, default=1.0, help="enlarge the photos F times")
    ap.add_argument("--fast-checkpoint", default="fast", help="--fast's network (none: skip)")
    args = ap.parse_args()

    from dad3dheads.benchmark.landmarks import landmark_nme
    from dad3dheads.data.images import load_rgb
    from dad3dheads.data.landmarks2d import load_landmark_dataset
    from dad3dheads.inference import Predictor, RetinaFaceDetector
    from dad3dheads.inference.default_model import resolve_checkpoint
    from dad3dheads.inference.detector import (
        DEFAULT_DETECT_SIZE,
        DETECT_MAX_PIXELS,
        Detection,
        match_face,
    )
    from dad3dheads.inference.predictor import FAST_DETECT_SIZE, FAST_SETTINGS
    from dad3dheads.inference.stability import aflw_euler_deg as _euler
    from dad3dheads.model.checkpoint import load_model

    samples = load_landmark_dataset("generic", args.gt)[: args.limit]
    model = load_model(resolve_checkpoint(args.checkpoint))
    detector = RetinaFaceDetector()
    small = FAST_DETECT_SIZE * FAST_DETECT_SIZE
    onnx = {"onnx": args.onnx} if args.onnx else {}
    full = {"detect_max_pixels": DETECT_MAX_PIXELS}
    before = {"backend": "torch", "torch_threads": None, **full}
    settings: dict[str, tuple[Any, dict[str, Any]]] = {
        "before": (model, before),
        f"default (detect {DEFAULT_DETECT_SIZE})": (model, {**onnx}),
        "onnx, one pass": (model, {"flip": False, "shift": 0.0, **full, **onnx}),
        f"one pass, detect {FAST_DETECT_SIZE}": (
            model,
            {"flip": False, "shift": 0.0, "detect_max_pixels": small, **onnx},
        ),
        "fast": (model, {**FAST_SETTINGS, **onnx}),
    }
    if args.fast_checkpoint != "none":
        fast_model = load_model(resolve_checkpoint(args.fast_checkpoint))
        name = f"--fast ({args.fast_checkpoint}: {fast_model.image_size} px)"
        settings[name] = (fast_model, dict(FAST_SETTINGS))
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in settings}
    seconds: dict[str, float] = dict.fromkeys(settings, 0.0)
    images = [load_rgb(s.image, exif_orientation=False) for s in samples]
    if args.upscale != 1.0:
        from dataclasses import replace

        from PIL import Image

        f = args.upscale
        images = [
            np.asarray(
                Image.fromarray(im).resize(
                    (round(im.shape[1] * f), round(im.shape[0] * f)), Image.Resampling.BICUBIC
                )
            )
            for im in images
        ]
        # corner-origin pixels: a point p of the photo is p * f of the enlarged one (up to
        # the rounding of the size)
        samples = [replace(s, landmarks=s.landmarks * f) for s in samples]
    for name, (net, kw) in settings.items():
        predictor = Predictor(net, detector=detector, batch_size=args.batch, **kw)
        predictor.predict(images[0])  # warm-up
        t = time.perf_counter()
        results = []
        for start in range(0, len(images), args.batch):
            results += predictor.predict_many(images[start : start + args.batch])
        seconds[name] = time.perf_counter() - t
        for s, res in zip(samples, results, strict=True):
            dets = [Detection(h.bbox, h.score) for h in res.heads]
            det = match_face(dets, s.landmarks)
            if det is None:
                rows[name].append({"found": False})
                continue
            head = res.heads[dets.index(det)]
            nme = landmark_nme(head.landmarks_68, s.landmarks, s.visible)
            rows[name].append(
                {"found": True, "box": head.bbox, "pose": _euler(head.rotation_matrix), **nme}
            )
    base = rows["before"]
    print(
        f"{len(samples)} faces of {args.gt}"
        + (f", enlarged {args.upscale:g}x" if args.upscale != 1.0 else "")
        + f"; model {args.checkpoint or 'shipped default'}"
    )
    print(
        "| setting | found | NME 68 | inner 51 | pose vs before (yaw / pitch / roll) | "
        "ms per face |"
    )
    print("|---|---|---|---|---|---|")
    for name, rs in rows.items():
        both = [(a, b) for a, b in zip(base, rs, strict=True) if a["found"] and b["found"]]
        found = [r for r in rs if r["found"]]
        d = {
            k: float(np.mean([abs(b["pose"][k] - a["pose"][k]) for a, b in both]))
            for k in ("yaw", "pitch", "roll")
        }
        print(
            f"| {name} | {len(found)} | {np.mean([r['nme68'] for r in found]):.2f} % | "
            f"{np.mean([r['nme51'] for r in found]):.2f} % | "
            f"{d['yaw']:.2f}° / {d['pitch']:.2f}° / {d['roll']:.2f}° | "
            f"{1000 * seconds[name] / len(samples):.1f} |"
        )
    from dad3dheads.inference.detector import reduction_factor

    sizes = np.array([im.shape[1::-1] for im in images])
    print(f"\nphotos: {sizes[:, 0].min()}-{sizes[:, 0].max()} x {sizes[:, 1].min()}-"
          f"{sizes[:, 1].max()} px")  # fmt: skip
    for size, key in ((DEFAULT_DETECT_SIZE, f"default (detect {DEFAULT_DETECT_SIZE})"),
                      (FAST_DETECT_SIZE, "fast")):  # fmt: skip
        pairs = [(a, b) for a, b in zip(base, rows[key], strict=True) if a["found"] and b["found"]]
        changes = np.array([_box_change(a["box"], b["box"]) for a, b in pairs])
        k = np.array([reduction_factor(int(w), int(h), size * size) for w, h in sizes])
        print(f"detected at {size} px: " + ", ".join(
            f"{int((k == f).sum())} photos at 1/{f}" for f in sorted(set(k.tolist()))))  # fmt: skip
        if len(changes):
            iou, shift, change = changes[:, 0], changes[:, 1], np.abs(changes[:, 2])
            print(
                f"  its box against full size, {len(changes)} faces: IoU mean {iou.mean():.3f}, "
                f"5th percentile {np.percentile(iou, 5):.3f}, min {iou.min():.3f}; centre shift "
                f"median {100 * np.median(shift):.1f} % of the box side (95th "
                f"{100 * np.percentile(shift, 95):.1f} %); size change median "
                f"{100 * np.median(change):.1f} % (95th {100 * np.percentile(change, 95):.1f} %)"
            )


if __name__ == "__main__":
    main()
