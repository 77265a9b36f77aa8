"""Benchmark reports: results.json, per-sample CSV, Markdown tables, plots, a terminal summary."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from ..data.format import atomic_write_bytes
from .score import BenchmarkResult

__all__ = ["summary", "write_report"]

_LABEL = {
    "nme_reprojection": "NME",
    "chamfer": "Chamfer",
    "pose_error": "Pose error",
    "pose_angle_deg": "Pose angle (deg)",
}


def _metrics(res: BenchmarkResult) -> list[str]:
    return list(res.overall)


def _label(metric: str) -> str:
    if metric.startswith("z") and metric.endswith("_accuracy"):
        return f"Z{metric[1:-9]} accuracy"
    return _LABEL.get(metric, metric)


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.4f}"


def markdown(res: BenchmarkResult) -> str:
    ms = _metrics(res)
    lines = ["# DAD-3DHeads benchmark", ""]
    s = res.settings
    lines.append(
        f"Topology `{s.get('topology')}`, Z_n mode `{s.get('zn_mode')}`; {res.counts['scored']} of "
        f"{res.counts['ground_truth']} samples scored, {res.counts['missing']} missing, "
        f"{res.counts['malformed']} malformed, {len(res.unknown)} predictions for ids not in "
        "the ground truth."
    )
    lines += ["", "## Overall and the paper's subsets (Table 4 layout)", ""]
    lines.append("| metric | overall | pose (atypical) | expression | occlusions |")
    lines.append("|---|---|---|---|---|")
    for m in ms:
        row = [_fmt(res.overall[m])] + [
            _fmt(res.subsets[k].get(m)) for k in ("pose", "expression", "occlusions")
        ]
        lines.append(f"| {_label(m)} | " + " | ".join(row) + " |")
    counts = [str(res.counts["scored"])] + [
        str(res.subsets[k]["samples"]) for k in ("pose", "expression", "occlusions")
    ]
    lines.append("| samples | " + " | ".join(counts) + " |")
    if res.attributes:
        lines += ["", "## Per attribute value", ""]
        for attr, values in res.attributes.items():
            lines += [
                f"### {attr}",
                "",
                "| value | samples | " + " | ".join(_label(m) for m in ms) + " |",
                "|---|---|" + "---|" * len(ms),
            ]
            for value, row in values.items():
                lines.append(
                    f"| {value} | {row['samples']} | "
                    + " | ".join(_fmt(row.get(m)) for m in ms)
                    + " |"
                )
            lines.append("")
    if res.zn_curve:
        lines += [
            "## Z_n accuracy versus n",
            "",
            "| n | " + " | ".join(res.zn_curve) + " |",
            "|---|" + "---|" * len(res.zn_curve),
            "| Z_n | " + " | ".join(_fmt(v) for v in res.zn_curve.values()) + " |",
            "",
        ]
    if res.missing:
        lines += ["## Missing predictions", "", ", ".join(res.missing), ""]
    if res.malformed:
        lines += (
            ["## Malformed predictions", ""] + [f"- {m['error']}" for m in res.malformed] + [""]
        )
    if res.unknown:
        lines += [
            "## Predictions for ids not in the ground truth (not scored)",
            "",
            ", ".join(res.unknown),
            "",
        ]
    return "\n".join(lines) + "\n"


def _plots(res: BenchmarkResult, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    ms = _metrics(res)
    for attr, values in res.attributes.items():
        fig, axes = plt.subplots(1, len(ms), figsize=(3.0 * len(ms), 2.8), dpi=100)
        for ax, m in zip(axes, ms, strict=True):
            names = list(values)
            ax.bar(names, [values[v].get(m) or 0.0 for v in names], color="#4c72b0")
            ax.set_title(_label(m), fontsize=9)
            ax.tick_params(axis="x", labelrotation=30, labelsize=7)
        fig.suptitle(attr, fontsize=10)
        fig.tight_layout()
        p = out / f"attribute_{attr.replace(' ', '_')}.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    if res.zn_curve:
        fig, ax = plt.subplots(figsize=(4, 3), dpi=100)
        ns = [int(k) for k in res.zn_curve]
        ax.plot(ns, [v if v is not None else float("nan") for v in res.zn_curve.values()], "o-")
        ax.set_xscale("log")
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.set_xlabel("n")
        ax.set_ylabel("Z_n accuracy")
        ax.set_title(f"Z_n accuracy ({res.settings.get('zn_mode')})", fontsize=9)
        fig.tight_layout()
        p = out / "zn_curve.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    return paths


def write_report(res: BenchmarkResult, out: Path) -> list[Path]:
    """Write every report file into ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    p = out / "results.json"
    atomic_write_bytes(p, json.dumps(res.to_json(), indent=2).encode())
    paths.append(p)
    buf = io.StringIO()
    ms = _metrics(res)
    attrs = sorted({a for r in res.per_sample for a in r["attributes"]})
    w = csv.writer(buf)
    w.writerow(["id", *ms, *attrs])
    for r in res.per_sample:
        w.writerow(
            [
                r["id"],
                *("" if r[m] is None else f"{r[m]:.6f}" for m in ms),
                *(str(r["attributes"].get(a, "")).lower() for a in attrs),
            ]
        )
    for m in res.missing:
        w.writerow([m, *(["missing"] * len(ms)), *([""] * len(attrs))])
    p = out / "per_sample.csv"
    atomic_write_bytes(p, buf.getvalue().encode())
    paths.append(p)
    p = out / "tables.md"
    atomic_write_bytes(p, markdown(res).encode())
    paths.append(p)
    paths += _plots(res, out)
    return paths


def summary(res: BenchmarkResult) -> str:
    """A short human summary for the terminal."""
    c = res.counts
    lines = [
        f"scored {c['scored']} / {c['ground_truth']} samples "
        f"({c['missing']} missing, {c['malformed']} malformed)"
    ]
    for m, v in res.overall.items():
        lines.append(f"  {_label(m):<18} {_fmt(v):>10}   (n = {c.get(m, 0)})")
    for k in ("pose", "expression", "occlusions"):
        sub = res.subsets[k]
        if sub["samples"]:
            vals = ", ".join(f"{_label(m)} {_fmt(sub.get(m))}" for m in res.overall)
            lines.append(f"  subset {k} ({sub['samples']}): {vals}")
    if res.missing:
        lines.append(
            f"  missing: {', '.join(res.missing[:10])}{' ...' if len(res.missing) > 10 else ''}"
        )
    for m in res.malformed[:5]:
        lines.append(f"  malformed: {m['error']}")
    if len(res.malformed) > 5:
        lines.append(f"  ... and {len(res.malformed) - 5} more malformed")
    if res.unknown:
        lines.append(
            f"  {len(res.unknown)} not in the ground truth (not scored): "
            f"{', '.join(res.unknown[:10])}{' ...' if len(res.unknown) > 10 else ''}"
        )
    return "\n".join(lines)
