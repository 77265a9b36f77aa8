"""Distributed training on this machine: ``dad3d train`` on one process against DDP on
several, at the same global batch.

Usage: python benchmarks/train_ddp.py [--config configs/mobile.yaml] [--samples 256]
                                      [--batch 16] [--processes 2] [--epochs 2]

Writes a synthetic training split of ``--samples`` heads (``dad3d synth``, the preset's
image size) and runs ``dad3d train --config CONFIG`` on it with ``data.cache=true``
for ``--epochs`` epochs, first on one process with ``data.batch_size=BATCH``, then with
``trainer.devices=PROCESSES trainer.strategy=ddp`` and ``BATCH / PROCESSES`` samples per
process (gloo on the CPU, or NCCL on GPUs with ``--accelerator gpu``). Prints, per run,
the whole command's wall time and the steps per second of the epochs after the first
(the cache, the processes' start and the first epoch's warm-up left out: the run's
time less that of the same run stopped after one epoch), and the load average.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def train(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "dad3dheads.cli.main", "train", *args],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="configs/mobile.yaml")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--accelerator", default="cpu")
    a = ap.parse_args()
    if a.batch % a.processes:
        ap.error("--batch must be a multiple of --processes")
    tmp = Path(tempfile.mkdtemp(prefix="dad3d-ddp-bench."))
    try:
        import yaml

        size = yaml.safe_load(Path(a.config).read_text())["model"]["image_size"] * 2
        root = tmp / "data"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "dad3dheads.cli.main",
                "synth",
                "--out",
                str(root),
                "--train",
                str(a.samples),
                "--val",
                "16",
                "--size",
                str(size),
                str(size),
                "--no-progress",
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        steps = a.samples // a.batch
        load = os.getloadavg()[0]
        rows = []
        for n in (1, a.processes):
            out = tmp / f"run{n}"
            common = [
                "--config",
                a.config,
                f"data.root={root}",
                f"trainer.out_dir={out}",
                "data.cache=true",
                "data.num_workers=0",
                f"data.batch_size={a.batch // n}",
                f"trainer.max_epochs={a.epochs}",
                f"trainer.accelerator={a.accelerator}",
                "trainer.max_time_minutes=null",
                "optim.schedule=cosine",
                "--no-progress",
            ]
            extra = [f"trainer.devices={n}", "trainer.strategy=" + ("ddp" if n > 1 else "auto")]
            once = train([*common, *extra, "trainer.max_epochs=1", f"trainer.out_dir={out}1"])
            wall = train(common + extra)
            # the later epochs' time: the whole run less a one-epoch run's
            rate = (a.epochs - 1) * steps / (wall - once) if wall > once else None
            rows.append((n, wall, rate))
        print(
            f"{a.samples} samples, global batch {a.batch}, {a.epochs} epochs of {steps} steps, "
            f"{os.cpu_count()} CPUs, load average {load:.2f} before, "
            f"{os.getloadavg()[0]:.2f} after"
        )
        print(
            "| processes | samples per process | wall s (whole command) | steps/s after epoch 1 |"
        )
        print("|---:|---:|---:|---:|")
        for n, wall, rate in rows:
            r = f"{rate:.2f}" if rate else "n/a (one epoch checkpoint)"
            print(f"| {n} | {a.batch // n} | {wall:.1f} | {r} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
