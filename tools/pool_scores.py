"""Pool the per-sample scores of several benchmark runs into one estimate.

    python tools/pool_scores.py fresh_score fresh2_score val_score [--metric pose_error]

Each argument is a ``dad3d benchmark score --out`` folder (or its
``per_sample.csv``). Prints, per folder and pooled, the mean of the metric,
its per-sample standard deviation and the standard error of the mean, and
the pooled mean per value of the ``pose`` attribute. One split of a few
hundred samples scatters by about ``sd / sqrt(n)``; pooling several unseen
splits tells a model's expected score more tightly than any one of them.
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
from pathlib import Path


def read_rows(path: Path) -> list[dict[str, str]]:
    csv_path = path / "per_sample.csv" if path.is_dir() else path
    if not csv_path.is_file():
        raise SystemExit(
            f"{csv_path}: no such file (expected a benchmark --out folder holding "
            "per_sample.csv, or that file)"
        )
    with csv_path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{csv_path}: no samples")
    return rows


def values(rows: list[dict[str, str]], metric: str, source: Path) -> list[float]:
    if metric not in rows[0]:
        raise SystemExit(f"{source}: no column {metric!r} (columns: {', '.join(rows[0])})")
    return [float(r[metric]) for r in rows if r[metric] not in ("", "nan")]


def summary(x: list[float]) -> str:
    sd = statistics.stdev(x) if len(x) > 1 else float("nan")
    se = sd / math.sqrt(len(x))
    return f"n {len(x):5d}  mean {statistics.fmean(x):.4f}  sd {sd:.4f}  se {se:.4f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scores", nargs="+", type=Path)
    ap.add_argument("--metric", default="pose_error")
    args = ap.parse_args()
    pooled: list[dict[str, str]] = []
    for path in args.scores:
        rows = read_rows(path)
        print(f"{path!s:40s} {summary(values(rows, args.metric, path))}")
        pooled += rows
    print(f"{'pooled':40s} {summary(values(pooled, args.metric, Path('pooled')))}")
    if "pose" in pooled[0]:
        for cls in sorted({r["pose"] for r in pooled}):
            part = [r for r in pooled if r["pose"] == cls]
            print(f"  pose {cls:33s} {summary(values(part, args.metric, Path(cls)))}")


if __name__ == "__main__":
    main()
