"""Inference speed of ``dad3d predict`` on the CPU: images/s one at a time and batched.

Usage: python benchmarks/predict_speed.py [--checkpoint CKPT] [--images 32] [--threads N]

Uses the shipped default model unless ``--checkpoint`` is given, on copies of
matplotlib's ``grace_hopper.jpg`` (one face, 512 x 600). Reported, each as
the median of 5 runs after a warm-up:

* detection only (RetinaFace, onnxruntime);
* the whole pipeline per image (detect, crop, network, head layer, mapping
  back), one image per call;
* the same with ``--images`` images per ``predict_many`` call (crops batched
  through the network);
* the network and head layer alone on a batch of crops.
Writing files (JSON / OBJ / overlay) is not included.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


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
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    import matplotlib.cbook as cbook
    from PIL import Image

    from dad3dheads.inference import Predictor

    image = np.asarray(Image.open(cbook.get_sample_data("grace_hopper.jpg")).convert("RGB"))
    predictor = Predictor.load(args.checkpoint, batch_size=args.images)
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
    net = _median_rate(lambda: predictor._run(crops, jobs), args.images)
    print(f"torch threads: {torch.get_num_threads()}; input {S} px; image 512 x 600, one face")
    print(f"detection only          : {det:7.1f} images/s")
    print(f"pipeline, one at a time : {single:7.1f} images/s")
    print(f"pipeline, {args.images} per call   : {batched:7.1f} images/s")
    print(f"network + head layer    : {net:7.1f} crops/s (batch {args.images})")


if __name__ == "__main__":
    main()
