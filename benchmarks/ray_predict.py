"""Throughput of ``dad3d predict --ray`` against the plain local run, on this machine.

Usage: python benchmarks/ray_predict.py [--images 200] [--workers 1,2] [--repeats 3]
                                        [--batch-size 8]

Writes ``--images`` one-face photos (the two public-domain portraits, mirrored, cut and
scaled in turn) to a temporary folder, then times, in interleaved rounds:

* the local run: ``dad3d predict PHOTOS --out OUT`` in a fresh process (its model load
  included, as a user would run it);
* the Ray run with each number of ``--workers``: ``dad3d predict PHOTOS --out OUT --ray
  local --ray-workers N`` in a fresh process (the local cluster's start, each worker's
  model load, prediction and writing included), and the same run's steady rate: images
  per second once every worker is predicting, from the files' modification times
  (the outputs written after the first tenth, over the time they took).

Every run writes a fresh output folder, and each Ray run's JSON files are compared with
the local run's (they must be equal). Prints the median of ``--repeats`` rounds per
setting and the machine's load average before and after, for ``docs/scale.md``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image


def write_photos(folder: Path, count: int) -> None:
    import matplotlib.cbook
    import skimage.data

    grace = np.asarray(
        Image.open(matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False))
    )
    bases = [np.asarray(skimage.data.astronaut()), grace]
    folder.mkdir(parents=True)
    for k in range(count):
        img = bases[k % 2]
        if (k // 2) % 2:
            img = img[:, ::-1]
        h, w = img.shape[:2]
        cut = 4 * ((k // 4) % 16)
        img = np.ascontiguousarray(img[cut : h - cut // 2, cut // 2 : w - cut])
        scale = 1.0 - 0.04 * (k % 5)
        size = (int(img.shape[1] * scale), int(img.shape[0] * scale))
        Image.fromarray(img).resize(size).save(folder / f"face_{k:04d}.jpg", quality=92)


def run(cmd: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def steady_rate(out: Path) -> float:
    """Images per second over the outputs after the first tenth (every worker started)."""
    times = sorted(p.stat().st_mtime for p in out.glob("*_overlay.png"))
    skip = len(times) // 10
    span = times[-1] - times[skip]
    return (len(times) - 1 - skip) / span if span > 0 else float("nan")


def same_json(a: Path, b: Path) -> bool:
    # the photos' JSON files (not the Ray run's record, .dad3d-ray.json)
    names = sorted(p.name for p in a.glob("face_*.json"))
    return names == sorted(p.name for p in b.glob("face_*.json")) and all(
        (a / n).read_bytes() == (b / n).read_bytes() for n in names
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--images", type=int, default=200)
    ap.add_argument("--workers", default="1,2", help="Ray worker counts, comma-separated")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch-size", type=int, default=8)
    a = ap.parse_args()
    workers = [int(w) for w in a.workers.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="dad3d-ray-bench."))
    dad3d = [sys.executable, "-m", "dad3dheads.cli.main", "predict"]
    try:
        photos = tmp / "photos"
        write_photos(photos, a.images)
        base = [*dad3d, str(photos), "--no-progress", "--batch-size", str(a.batch_size)]
        run([*base, "--out", str(tmp / "warm")])  # the ONNX export, the OS's file cache
        load_before = os.getloadavg()
        local: list[float] = []
        ray_wall: dict[int, list[float]] = {w: [] for w in workers}
        ray_rate: dict[int, list[float]] = {w: [] for w in workers}
        equal = True
        for r in range(a.repeats):
            out = tmp / f"local{r}"
            local.append(run([*base, "--out", str(out)]))
            for w in workers:
                rout = tmp / f"ray{w}_{r}"
                ray_wall[w].append(
                    run([*base, "--out", str(rout), "--ray", "local", "--ray-workers", str(w)])
                )
                ray_rate[w].append(steady_rate(rout))
                equal &= same_json(out, rout)
        load_after = os.getloadavg()
        n = a.images
        print(
            f"{n} photos, batch {a.batch_size}, {a.repeats} rounds, {os.cpu_count()} CPUs; "
            f"load average {load_before[0]:.2f} before, {load_after[0]:.2f} after; "
            f"JSON equal to the local run: {equal}"
        )
        print("| run | wall s (median) | images/s, whole command | images/s, steady |")
        print("|---|---:|---:|---:|")
        t = statistics.median(local)
        print(f"| local (`dad3d predict`) | {t:.1f} | {n / t:.1f} | |")
        for w in workers:
            t = statistics.median(ray_wall[w])
            rate = statistics.median(ray_rate[w])
            print(f"| `--ray local --ray-workers {w}` | {t:.1f} | {n / t:.1f} | {rate:.1f} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
