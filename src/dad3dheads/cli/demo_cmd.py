"""``dad3d demo --out DIR``: the whole toolkit on its built-in defaults, in one command.

1. ``dad3d synth``: a small synthetic dataset (test split) with the open head model;
2. ``dad3d predict-dataset``: the shipped default model (or ``--checkpoint``) on it;
3. ``dad3d benchmark score``: the published metrics, per subset and attribute;
4. ``dad3d predict``: the public-domain photos that installed packages ship
   (scikit-image's ``astronaut.png``, matplotlib's ``grace_hopper.jpg``);
5. ``DIR/report.html``: the tables, the plots, a sample sheet and the overlays
   (``DIR/demo.json``: the same in machine-readable form).
"""

from __future__ import annotations

import argparse
import html
import json
import shutil
import time
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._args import int_at_least


def register(sub: Any) -> None:
    p = sub.add_parser(
        "demo",
        help="synthesise, predict, score and predict on photos; write DIR/report.html",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--checkpoint", help="a dad3d train checkpoint (default: the shipped model)")
    p.add_argument("--test", type=int_at_least(1), default=100, help="synthetic test images")
    p.add_argument("--seed", type=int, default=2026, help="synthetic data seed")
    p.add_argument(
        "--workers", type=int_at_least(1), default=2, help="synthesis processes (default 2)"
    )
    p.add_argument("--overwrite", action="store_true", help="replace an earlier demo in --out")
    p.set_defaults(func=run)


def sample_photos(out: Path) -> list[Path]:
    """Copy the packaged public-domain photos into ``out``; returns their paths."""
    import matplotlib.cbook as cbook
    import numpy as np
    import skimage.data
    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    p = out / "astronaut.png"
    Image.fromarray(np.asarray(skimage.data.astronaut())).save(p)
    paths.append(p)
    src = Path(str(cbook.get_sample_data("grace_hopper.jpg", asfileobj=False)))
    shutil.copyfile(src, out / "grace_hopper.jpg")
    paths.append(out / "grace_hopper.jpg")
    return paths


def _step(title: str, argv: list[str], log: list[dict[str, Any]]) -> None:
    from .main import main

    print(f"\n== {title}: dad3d {' '.join(argv)}")
    t = time.perf_counter()
    rc = main(argv)
    seconds = time.perf_counter() - t
    log.append({"step": title, "command": "dad3d " + " ".join(argv), "seconds": seconds, "rc": rc})
    if rc != 0:
        raise InputError(f"demo step {title!r} failed (exit code {rc}): dad3d {' '.join(argv)}")


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    if (out / "report.html").exists() and not args.overwrite:
        raise InputError(
            f"{out}: holds an earlier demo (report.html); use --overwrite or another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    data, sub = out / "data", out / "submission.json"
    bench, pred = out / "benchmark", out / "photos_out"
    ckpt = ["--checkpoint", args.checkpoint] if args.checkpoint else []
    log: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    _step(
        "synthesise",
        ["synth", "--out", str(data), "--test", str(args.test), "--seed", str(args.seed),
         "--workers", str(args.workers), "--overwrite", "--no-progress"],
        log,
    )  # fmt: skip
    _step(
        "sample sheet",
        ["dataset", "sheet", str(data), "--split", "test", "--out",
         str(out / "sample_sheet.png")],
        log,
    )  # fmt: skip
    _step(
        "predict the test split",
        ["predict-dataset", *ckpt, "--dataset", str(data), "--split", "test", "--out", str(sub)],
        log,
    )  # fmt: skip
    _step(
        "score",
        ["benchmark", "score", "--dataset", str(data), "--split", "test", "--submission",
         str(sub), "--head-model", "open", "--strict", "--out", str(bench),
         "--workers", str(args.workers)],
        log,
    )  # fmt: skip
    photos = sample_photos(out / "photos")
    _step(
        "predict on photos",
        ["predict", *map(str, photos), *ckpt, "--out", str(pred), "--no-progress"],
        log,
    )  # fmt: skip
    total = time.perf_counter() - t0
    report = write_html(out, bench, pred, photos, log, total, args)
    summary = {
        "model": args.checkpoint or "default",
        "test_images": args.test,
        "seed": args.seed,
        "seconds": total,
        "steps": log,
        "benchmark": json.loads((bench / "results.json").read_text()).get("overall"),
        "photos": {p.name: json.loads((pred / f"{p.stem}.json").read_text()) for p in photos},
    }
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(f"\nwrote {report} and {out / 'demo.json'} ({total:.0f} s in all)")
    return 0


def _md_table_to_html(md: str) -> str:
    """The benchmark's tables.md (headings, paragraphs, pipe tables) as HTML."""
    parts, rows = [], []

    def flush() -> None:
        if rows:
            head, *body = rows
            cells = "".join(f"<th>{html.escape(c)}</th>" for c in head)
            trs = "".join(
                "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in body
            )
            parts.append(f"<table><tr>{cells}</tr>{trs}</table>")
            rows.clear()

    for line in md.splitlines():
        s = line.strip()
        if s.startswith("|"):
            cells = [c.strip() for c in s.strip("|").split("|")]
            if not all(set(c) <= set("-: ") for c in cells):
                rows.append(cells)
            continue
        flush()
        if s.startswith("#"):
            level = min(len(s) - len(s.lstrip("#")) + 1, 4)
            parts.append(f"<h{level}>{html.escape(s.lstrip('#').strip())}</h{level}>")
        elif s:
            parts.append(f"<p>{html.escape(s)}</p>")
    flush()
    return "\n".join(parts)


def write_html(
    out: Path,
    bench: Path,
    pred: Path,
    photos: list[Path],
    log: list[dict[str, Any]],
    total: float,
    args: argparse.Namespace,
) -> Path:
    from .. import __version__
    from ..inference import DEFAULT_MODEL_LABEL

    def rel(p: Path) -> str:
        return html.escape(str(p.relative_to(out)))

    model = args.checkpoint or f"the shipped default model ({DEFAULT_MODEL_LABEL})"
    tables = _md_table_to_html((bench / "tables.md").read_text())
    plots = "".join(
        f'<figure><img src="{rel(p)}"><figcaption>{html.escape(p.stem)}</figcaption></figure>'
        for p in sorted(bench.glob("*.png"))
    )
    photo_parts = []
    for ph in photos:
        res = json.loads((pred / f"{ph.stem}.json").read_text())
        lines = [f"{len(res['heads'])} head(s)"]
        for k, h in enumerate(res["heads"]):
            e = h["euler_deg"]
            lines.append(
                f"head {k}: score {h['score']:.3f}, yaw {e['yaw']:.1f}, pitch {e['pitch']:.1f}, "
                f"roll {e['roll']:.1f} deg ({h['euler_convention']}); mesh {ph.stem}_{k}.obj"
            )
        caption = html.escape(f"{ph.name}: {'; '.join(lines)}")
        photo_parts.append(
            f'<figure><img src="{rel(pred / (ph.stem + "_overlay.png"))}">'
            f"<figcaption>{caption}</figcaption></figure>"
        )
    steps = "".join(
        f"<tr><td>{html.escape(s['step'])}</td><td><code>{html.escape(s['command'])}</code></td>"
        f"<td>{s['seconds']:.1f}</td></tr>"
        for s in log
    )
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>dad3dheads demo</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em; max-width: 1200px; }}
table {{ border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }}
td, th {{ border: 1px solid #ccc; padding: 3px 8px; text-align: right; }}
th {{ background: #f2f2f2; }} td:first-child, th:first-child {{ text-align: left; }}
figure {{ display: inline-block; margin: 0.5em; vertical-align: top; max-width: 560px; }}
figure img {{ max-width: 100%; border: 1px solid #ddd; }}
code {{ font-size: 0.85em; }}
</style></head><body>
<h1>dad3dheads demo</h1>
<p>dad3dheads {html.escape(__version__)}; model: {html.escape(str(model))};
{args.test} synthetic test images (seed {args.seed}); {total:.0f} s in all.
Scores on synthetic data say how well the pipeline works end to end, not how a
model does on real photos.</p>
<h2>Benchmark on the synthetic test split</h2>
{tables}
<h2>Plots</h2>
{plots}
<h2>Synthetic test samples (ground truth)</h2>
<figure><img src="sample_sheet.png"></figure>
<h2>Photos (public domain, shipped by scikit-image and matplotlib)</h2>
{"".join(photo_parts)}
<h2>Steps</h2>
<table><tr><th>step</th><th>command</th><th>seconds</th></tr>{steps}</table>
</body></html>
"""
    path = out / "report.html"
    path.write_text(page)
    return path
