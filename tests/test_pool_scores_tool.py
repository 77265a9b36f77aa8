"""tools/pool_scores.py: pooled means over several benchmark --out folders."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "pool_scores.py"


def _write(folder: Path, rows: list[tuple[float, str]]) -> Path:
    folder.mkdir()
    lines = ["id,pose_error,pose"] + [f"s{i},{e},{p}" for i, (e, p) in enumerate(rows)]
    (folder / "per_sample.csv").write_text("\n".join(lines) + "\n")
    return folder


def _run(*args: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(TOOL), *map(str, args)], capture_output=True, text=True
    )


def test_pools_samples_not_split_means(tmp_path: Path) -> None:
    a = _write(tmp_path / "a", [(0.1, "front"), (0.3, "atypical")])
    b = _write(tmp_path / "b", [(0.2, "front"), (0.2, "front"), (0.2, "front"), (0.6, "atypical")])
    out = _run(a, b)
    assert out.returncode == 0, out.stderr
    lines = {
        line.split()[0] + (line.split()[1] if line.startswith("  ") else ""): line
        for line in out.stdout.splitlines()
    }
    # 6 samples: (0.1 + 0.3 + 0.2 * 3 + 0.6) / 6, not the mean of the two split means
    assert "n     6  mean 0.2667" in lines["pooled"]
    assert "n     2  mean 0.4500" in lines["poseatypical"]
    assert "n     4  mean 0.1750" in lines["posefront"]


def test_missing_folder_or_metric_is_a_clear_error(tmp_path: Path) -> None:
    out = _run(tmp_path / "nothere")
    assert out.returncode != 0 and "nothere" in out.stderr and "per_sample.csv" in out.stderr
    a = _write(tmp_path / "a", [(0.1, "front")])
    out = subprocess.run(
        [sys.executable, str(TOOL), str(a), "--metric", "nme"], capture_output=True, text=True
    )
    assert out.returncode != 0 and "no column 'nme'" in out.stderr
