"""Frames per second of ``dad3d predict clip.mp4`` (the video path) on a 640 x 480 clip.

Usage: python benchmarks/video_speed.py [--frames 150] [--checkpoint CKPT]
                                        [--detect-every 5] [--repeats 2]
                                        [--size 640x480] [--only LABEL[,LABEL...]]

The clip: scikit-image's ``astronaut.png`` (public domain, one face), moved and zoomed
smoothly frame by frame so that it fills a 640 x 480 picture (a slow sway of +-13 px
and a +-4 % zoom, the face about 130 px tall), as a webcam-sized H.264 ``.mp4``
(written by :class:`dad3dheads.video.VideoWriter`). ``--size 1920x1080`` or
``3840x2160`` makes the same clip at that size (the face scaled with the picture's
height: about 290 / 585 px tall), for the large-input path (detection on a reduced
copy, crops from the full frame, the overlay written at most 1080p);
``--only torch,fast`` runs only the configurations named.

Each configuration runs :func:`dad3dheads.video.predict_video` (what the command runs
after loading the model) on the whole clip, the best of ``--repeats`` runs after a
warm-up, and reports frames per second and milliseconds per frame for each stage
(decoding, detection, the crop + network + head layer, smoothing, the JSON Lines, the
overlay drawn and encoded). The configurations:

* ``default``: ``Predictor.load()`` as it is (``dad3d predict clip.mp4``: the mirror
  flip on the ONNX backend, one thread, detection at 512 px), the detector on the whole
  frame every ``--detect-every`` frames, smoothing on, overlay on;
* ``torch``: one pass in the torch backend on one thread, the same otherwise
  (``dad3d predict clip.mp4 --no-flip --shift 0 --backend torch``);
* ``torch, no overlay``: the same with ``--no-overlay`` (the JSON Lines only);
* ``torch, detect every frame``: ``--detect-every 1`` (no following by landmarks);
* ``torch, 2 threads``: torch set to 2 threads for that run (on the first 30 frames);
  every other run has torch on one thread, as ``dad3d predict`` sets it;
* ``fast`` / ``fast, no overlay``: ``Predictor(**FAST_SETTINGS)`` (the ONNX backend and
  the reduced detection of ``dad3d predict --fast``) when this version has it;
* ``fast, onnxruntime 1 thread``: the same with ``onnx_threads=1``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

W, H = 640, 480  # set by --size


def make_clip(path: Path, frames: int, fps: float = 30.0) -> None:
    """The astronaut swaying and zooming in a 640 x 480 picture, as an H.264 .mp4."""
    import skimage.data
    from PIL import Image

    from dad3dheads.video import VideoWriter

    photo = Image.fromarray(np.asarray(skimage.data.astronaut()))
    with VideoWriter(path, fps, (W, H)) as writer:
        for i in range(frames):
            t = i / fps
            # picture pixels per photo pixel: the photo always fills the picture (a face
            # some 130 px tall, as in a webcam's frame)
            zoom = (1.35 + 0.05 * np.sin(2 * np.pi * 0.2 * t)) * H / 480
            cx = 256 + 10 * np.sin(2 * np.pi * 0.3 * t)  # photo point at the picture centre
            cy = 200 + 10 * np.cos(2 * np.pi * 0.25 * t)
            # PIL's affine maps output pixels to input ones: x_in = a x + b y + c
            a = 1 / zoom
            frame = photo.transform(
                (W, H),
                Image.Transform.AFFINE,
                (a, 0, cx - a * W / 2, 0, a, cy - a * H / 2),
                resample=Image.Resampling.BILINEAR,
            )
            writer.write(np.asarray(frame))


def run(predictor, clip: Path, out: Path, repeats: int, **options) -> dict[str, float]:
    """The best of ``repeats`` runs (after a warm-up of 10 frames' worth): frames/s and
    ms per frame per stage."""
    import torch

    from dad3dheads.video import TrackerParams, VideoOptions, predict_video

    tracker = TrackerParams(detect_every=options.pop("detect_every"))
    threads = options.pop("torch_threads", 1)
    opts = VideoOptions(tracker=tracker, progress=False, **options)
    best = None
    torch.set_num_threads(threads)  # this script's process: one thread but where asked
    try:
        for _ in range(repeats):
            res = predict_video(predictor, clip, out, "bench", opts)
            if best is None or res.seconds < best.seconds:
                best = res
    finally:
        torch.set_num_threads(1)
    assert best is not None
    row = {"fps": best.frames_per_second, "frames": best.frames}
    row.update({k: 1000 * v / best.frames for k, v in best.timings.items()})
    row["tracks"] = len(best.tracks)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--detect-every", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--size", default="640x480", help="WxH of the clip")
    ap.add_argument("--only", help="comma-separated configuration labels to run")
    args = ap.parse_args()
    global W, H
    W, H = (int(v) for v in args.size.lower().split("x"))
    from dad3dheads.inference import Predictor
    from dad3dheads.inference import predictor as predictor_module

    fast = getattr(predictor_module, "FAST_SETTINGS", None)
    n = args.detect_every
    one = {"flip": False, "shift": 0, "backend": "torch"}
    configs: list[tuple[str, dict, dict]] = [
        ("default", {}, {"detect_every": n}),
        ("torch", one, {"detect_every": n}),
        ("torch, no overlay", one, {"detect_every": n, "overlay": False}),
        ("torch, detect every frame", one, {"detect_every": 1}),
        # on the first 30 frames: on a loaded machine a pass can take a second here
        ("torch, 2 threads", one, {"detect_every": n, "torch_threads": 2, "short": True}),
    ]
    if fast is not None:
        configs += [
            ("fast", dict(fast), {"detect_every": n}),
            ("fast, no overlay", dict(fast), {"detect_every": n, "overlay": False}),
            ("fast, onnxruntime 1 thread", {**fast, "onnx_threads": 1}, {"detect_every": n}),
        ]
    if args.only:
        wanted = {w.strip() for w in args.only.split(",")}
        configs = [c for c in configs if c[0] in wanted]
    with tempfile.TemporaryDirectory() as tmp:
        clip, warm = Path(tmp) / f"astronaut_{W}x{H}.mp4", Path(tmp) / "warm.mp4"
        short = Path(tmp) / "short.mp4"
        make_clip(clip, args.frames)
        make_clip(warm, 10)
        make_clip(short, min(30, args.frames))
        out = Path(tmp) / "out"
        predictors: dict[str, object] = {}
        rows = []
        for label, settings, options in configs:
            key = repr(sorted(settings.items()))
            if key not in predictors:
                # the fast path runs the shipped fast model, as predict --fast does
                ckpt = args.checkpoint or ("fast" if label.startswith("fast") else None)
                predictors[key] = Predictor.load(ckpt, **settings)
                run(predictors[key], warm, out, 1, detect_every=n)  # sessions, caches
            which = short if options.pop("short", False) else clip
            rows.append((label, run(predictors[key], which, out, args.repeats, **options)))
    load = os.getloadavg()
    print(
        f"\n{W} x {H} H.264 clips, whole-frame detection every {n} frames unless said, "
        f"each head confirmed on its region every frame; "
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
        f"{time.strftime('%Y-%m-%d %H:%M')}\n"
    )
    stages = ("decode", "detect", "predict", "smooth", "write", "overlay")
    print("| configuration | frames | frames/s | " + " | ".join(f"{s} ms" for s in stages) + " |")
    print("|---|---:|---:|" + "---:|" * len(stages))
    for label, r in rows:
        cells = " | ".join(f"{r[s]:.1f}" for s in stages)
        print(f"| {label} | {r['frames']} | {r['fps']:.1f} | {cells} |")
    if fast is None:
        print("\n(this version has no FAST_SETTINGS: the fast path was not measured)")


if __name__ == "__main__":
    main()
