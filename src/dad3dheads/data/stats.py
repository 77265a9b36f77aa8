"""``dad3d dataset stats``: attribute counts (JSON) and histograms like the paper's Fig. 3."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from ..io import atomic_write_json
from .format import ATTRIBUTES, SPLITS, read_split, resolve_root, split_file

__all__ = ["dataset_stats", "plot_stats"]


def dataset_stats(root: str | Path, splits: list[str] | None = None) -> dict[str, Any]:
    """``{split: {"samples": n, "attributes": {key: {value: count}}}}``."""
    dataset_dir = resolve_root(root)
    if splits is None:
        splits = [s for s in SPLITS if split_file(dataset_dir, s).exists()]
    out: dict[str, Any] = {}
    for split in splits:
        records = read_split(dataset_dir, split)
        counts: dict[str, Counter[str]] = {k: Counter() for k in ATTRIBUTES}
        missing = 0
        for r in records:
            if r.attributes is None:
                missing += 1
                continue
            for key in ATTRIBUTES:
                if key in r.attributes:
                    counts[key][str(r.attributes[key]).lower()] += 1
        out[split] = {
            "samples": len(records),
            "without_attributes": missing,
            "attributes": {
                k: {str(v).lower(): counts[k].get(str(v).lower(), 0) for v in ATTRIBUTES[k]}
                for k in ATTRIBUTES
            },
        }
    return out


def plot_stats(stats: dict[str, Any], out_dir: Path) -> list[Path]:
    """One bar chart per attribute (splits side by side) plus ``counts.json``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out_dir / "counts.json", stats)
    written = [out_dir / "counts.json"]
    splits = list(stats)
    fig, axes = plt.subplots(1, len(ATTRIBUTES), figsize=(3.0 * len(ATTRIBUTES), 3.2), dpi=110)
    for ax, key in zip(axes, ATTRIBUTES, strict=True):
        values = [str(v).lower() for v in ATTRIBUTES[key]]
        x = np.arange(len(values))
        width = 0.8 / max(len(splits), 1)
        for k, split in enumerate(splits):
            n = max(stats[split]["samples"] - stats[split]["without_attributes"], 1)
            frac = [100.0 * stats[split]["attributes"][key][v] / n for v in values]
            ax.bar(x + k * width, frac, width, label=split)
        ax.set_xticks(x + width * (len(splits) - 1) / 2, values, rotation=30, fontsize=7)
        ax.set_title(key, fontsize=9)
        ax.set_ylabel("% of samples", fontsize=7)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path = out_dir / "attributes.png"
    fig.savefig(path)
    plt.close(fig)
    written.append(path)
    return written
