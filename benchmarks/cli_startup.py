"""How long ``dad3d`` takes to answer ``--version``, ``--help`` and each verb's ``--help``.

Usage: python benchmarks/cli_startup.py [--repeats 5]

Each command runs as a fresh process (the installed ``dad3d`` script when it is on
PATH, else ``python -m dad3dheads.cli.main``); the median wall time of ``--repeats``
runs is printed, beside a bare ``python -c pass`` for the interpreter's own start.
The target is 0.5 s or less for every line (the parsers import no numpy, torch or
Lightning; each verb imports what it needs when it runs).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time


def _time(cmd: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    script = shutil.which("dad3d")
    base = [script] if script else [sys.executable, "-m", "dad3dheads.cli.main"]
    lines = [("python -c pass", [sys.executable, "-c", "pass"])]
    for argv in (
        ["--version"],
        ["--help"],
        ["predict", "--help"],
        ["train", "--help"],
        ["benchmark", "score", "--help"],
        ["synth", "--help"],
        ["dataset", "check", "--help"],
    ):
        lines.append(("dad3d " + " ".join(argv), base + argv))
    worst = 0.0
    for label, cmd in lines:
        t = _time(cmd, args.repeats)
        if label.startswith("dad3d"):
            worst = max(worst, t)
        print(f"{label:32s} {t * 1000:7.0f} ms")
    print(f"slowest dad3d line: {worst * 1000:.0f} ms (target <= 500 ms)")


if __name__ == "__main__":
    main()
