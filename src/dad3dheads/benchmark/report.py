"""Benchmark reports: results.json, per-sample CSV, Markdown tables, plots, a terminal summary."""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from html import escape as html_escape
from pathlib import Path

from ..io import atomic_write_bytes
from .score import BenchmarkResult

__all__ = ["html", "markdown", "report_blocks", "summary", "write_report"]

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


@dataclass(frozen=True)
class Heading:
    """A section title; ``level`` 1 is the report's own."""

    level: int
    text: str


@dataclass(frozen=True)
class Text:
    """A paragraph: ``runs`` alternate prose and code (odd positions are code)."""

    runs: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    """A table of strings; ``spaced``: a blank line follows it in Markdown."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    spaced: bool = True


@dataclass(frozen=True)
class Items:
    """A bulleted list."""

    items: tuple[str, ...]


Block = Heading | Text | Table | Items


def report_blocks(res: BenchmarkResult) -> list[Block]:
    """The report's content, once: :func:`markdown` (``tables.md``) and :func:`html`
    write it out."""
    ms = _metrics(res)
    s, c = res.settings, res.counts
    blocks: list[Block] = [
        Heading(1, "DAD-3DHeads benchmark"),
        Text(
            (
                "Topology ",
                str(s.get("topology")),
                ", Z_n mode ",
                str(s.get("zn_mode")),
                f"; {c['scored']} of {c['ground_truth']} samples scored, {c['missing']} "
                f"missing, {c['malformed']} malformed, {len(res.unknown)} predictions for "
                "ids not in the ground truth.",
            )
        ),
        Heading(2, "Overall and the paper's subsets (Table 4 layout)"),
    ]
    subsets = ("pose", "expression", "occlusions")
    rows = [
        (_label(m), _fmt(res.overall[m]), *(_fmt(res.subsets[k].get(m)) for k in subsets))
        for m in ms
    ]
    rows.append(("samples", str(c["scored"]), *(str(res.subsets[k]["samples"]) for k in subsets)))
    header = ("metric", "overall", "pose (atypical)", "expression", "occlusions")
    # (tables.md has always had no blank line here when no attribute table follows)
    blocks.append(Table(header, tuple(rows), spaced=bool(res.attributes)))
    if res.attributes:
        blocks.append(Heading(2, "Per attribute value"))
        for attr, values in res.attributes.items():
            blocks.append(Heading(3, attr))
            blocks.append(
                Table(
                    ("value", "samples", *(_label(m) for m in ms)),
                    tuple(
                        (str(value), str(row["samples"]), *(_fmt(row.get(m)) for m in ms))
                        for value, row in values.items()
                    ),
                )
            )
    if res.zn_curve:
        blocks.append(Heading(2, "Z_n accuracy versus n"))
        blocks.append(
            Table(
                ("n", *res.zn_curve),
                (("Z_n", *(_fmt(v) for v in res.zn_curve.values())),),
            )
        )
    if res.missing:
        blocks += [Heading(2, "Missing predictions"), Text((", ".join(res.missing),))]
    if res.malformed:
        blocks += [
            Heading(2, "Malformed predictions"),
            Items(tuple(m["error"] for m in res.malformed)),
        ]
    if res.unknown:
        blocks += [
            Heading(2, "Predictions for ids not in the ground truth (not scored)"),
            Text((", ".join(res.unknown),)),
        ]
    return blocks


def _md_row(cells: tuple[str, ...]) -> str:
    return "| " + " | ".join(cells) + " |"


def markdown(res: BenchmarkResult) -> str:
    """``tables.md``: the report as Markdown."""
    lines: list[str] = []
    for b in report_blocks(res):
        if isinstance(b, Heading):
            lines += ["#" * b.level + " " + b.text, ""]
        elif isinstance(b, Text):
            lines += ["".join(f"`{r}`" if i % 2 else r for i, r in enumerate(b.runs)), ""]
        elif isinstance(b, Table):
            lines += [_md_row(b.header), "|" + "---|" * len(b.header)]
            lines += [_md_row(r) for r in b.rows]
            if b.spaced:
                lines.append("")
        else:
            lines += [f"- {item}" for item in b.items] + [""]
    return "\n".join(lines) + "\n"


def html(res: BenchmarkResult, top_level: int = 1) -> str:
    """The report as an HTML fragment (headings from ``<h{top_level}>``, at most ``<h4>``)."""
    esc = html_escape
    parts: list[str] = []
    for b in report_blocks(res):
        if isinstance(b, Heading):
            level = min(b.level + top_level - 1, 4)
            parts.append(f"<h{level}>{esc(b.text)}</h{level}>")
        elif isinstance(b, Text):
            text = "".join(
                f"<code>{esc(r)}</code>" if i % 2 else esc(r) for i, r in enumerate(b.runs)
            )
            parts.append(f"<p>{text}</p>")
        elif isinstance(b, Table):
            head = "".join(f"<th>{esc(cell)}</th>" for cell in b.header)
            body = "".join(
                "<tr>" + "".join(f"<td>{esc(cell)}</td>" for cell in r) + "</tr>" for r in b.rows
            )
            parts.append(f"<table><tr>{head}</tr>{body}</table>")
        else:
            parts.append("<ul>" + "".join(f"<li>{esc(i)}</li>" for i in b.items) + "</ul>")
    return "\n".join(parts)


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
    for bad in res.malformed[:5]:
        lines.append(f"  malformed: {bad['error']}")
    if len(res.malformed) > 5:
        lines.append(f"  ... and {len(res.malformed) - 5} more malformed")
    if res.unknown:
        lines.append(
            f"  {len(res.unknown)} not in the ground truth (not scored): "
            f"{', '.join(res.unknown[:10])}{' ...' if len(res.unknown) > 10 else ''}"
        )
    return "\n".join(lines)
