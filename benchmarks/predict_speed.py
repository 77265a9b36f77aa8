"""Inference speed of ``dad3d predict`` on the CPU: images/s one at a time and batched.

Usage: python benchmarks/predict_speed.py [--checkpoint CKPT] [--images 32] [--threads N]
                                         [--no-flip] [--shift PX]

Uses the shipped default model unless ``--checkpoint`` is given, on copies of
matplotlib's ``grace_hopper.jpg`` (one face, 512 x 600). Reported, each as
the median of 5 runs after a warm-up:

* detection only (RetinaFace, onnxruntime);
* the whole pipeline per image (detect, crop, network, head layer, mapping
  back), one image per call;
* the same with ``--images`` images per ``predict_many`` call (crops batched
  through the network);
* the network and head layer alone on a batch of crops: one pass, with the
  flip averaging, and with the flip and the test-time shifts (the pipeline
  lines use the defaults unless ``--no-flip`` or ``--shift``);
* milliseconds per one-face photo for the whole pipeline, one image per call,
  for each inference mode side by side: one pass (``--no-flip --shift 0``),
  flip averaging only (``--shift 0``), flip and shifts (``--flip --shift 2``).
Writing files (JSON / OBJ / overlay) is not included.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

TTA_SHIFT = 2.0  # crop pixels: the shifted views of the flip + shifts mode


def _median_rate(fn, n_items: int, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return n_items / statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint")
    ap.add_argument("--images", type=int, default=32)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--no-flip", action="store_true", help="pipeline without flip averaging")
    ap.add_argument("--shift", type=float, default=None, help="pipeline test-time shift, crop px")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    import matplotlib.cbook as cbook
    from PIL import Image

    from dad3dheads.inference import Predictor

    image = np.asarray(Image.open(cbook.get_sample_data("grace_hopper.jpg")).convert("RGB"))
    predictor = Predictor.load(
        args.checkpoint, batch_size=args.images, flip=not args.no_flip, shift=args.shift
    )
    images = [image] * args.images
    predictor.predict(image)  # warm-up (detector session, first conv calls)
    det = _median_rate(lambda: [predictor.detect(im) for im in images[:8]], 8)
    single = _median_rate(lambda: [predictor.predict(im) for im in images[:8]], 8)
    batched = _median_rate(lambda: predictor.predict_many(images), len(images))
    S = predictor.size
    crops = np.random.default_rng(0).uniform(0, 1, (args.images, S, S, 3)).astype(np.float32)
    from dad3dheads.inference.detector import Detection
    from dad3dheads.inference.predictor import _Job

    h = predictor.predict(image).heads[0]
    jobs = [_Job(0, Detection(h.bbox, h.score), h.head_box, h.crop)] * args.images
    sizes = [(image.shape[1], image.shape[0])] * args.images
    from dad3dheads.inference.tta import diagonal_shifts

    flip, shifts = predictor.flip, predictor.shifts
    nets = {}
    for name, f, s in [
        ("one", False, 0.0),
        ("flip", True, 0.0),
        ("flip+shift", True, predictor.shift or TTA_SHIFT),
    ]:
        predictor.flip, predictor.shifts = f, diagonal_shifts(s)
        nets[name] = _median_rate(lambda: predictor._run(crops, jobs, sizes), args.images)
    per_mode = {}
    for name, f, s in [
        ("one pass", False, 0.0),
        ("flip", True, 0.0),
        ("flip + shifts", True, TTA_SHIFT),
    ]:
        p = Predictor(predictor.model, detector=predictor.detector, flip=f, shift=s)
        p.predict(image)
        per_mode[name] = 1000.0 / _median_rate(lambda p=p: [p.predict(im) for im in images[:8]], 8)
    predictor.flip, predictor.shifts = flip, shifts
    print(
        f"torch threads: {torch.get_num_threads()}; input {S} px; image 512 x 600, one face; "
        f"pipeline flip averaging {'on' if flip else 'off'}, shift {predictor.shift:g} px"
    )
    print(f"detection only          : {det:7.1f} images/s")
    print(f"pipeline, one at a time : {single:7.1f} images/s")
    print(f"pipeline, {args.images} per call   : {batched:7.1f} images/s")
    print(f"network + head layer    : {nets['one']:7.1f} crops/s (batch {args.images}, one pass)")
    print(f"  with flip averaging   : {nets['flip']:7.1f} crops/s")
    print(f"  with flip and shifts  : {nets['flip+shift']:7.1f} crops/s (5 shifted views)")
    for name, ms in per_mode.items():
        print(f"whole predict, {name:13s}: {ms:7.1f} ms per one-face photo")


if __name__ == "__main__":
    main()
