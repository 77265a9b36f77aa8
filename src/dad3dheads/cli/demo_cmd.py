"""``dad3d demo --out DIR``: the whole toolkit on its built-in defaults, in one command.

1. ``dad3d synth``: a small synthetic dataset (test split) with the open head model
   (and ``dad3d dataset sheet``: a contact sheet of it);
2. ``dad3d predict-dataset``: the shipped default model (or ``--checkpoint``) on it;
3. ``dad3d benchmark score``: the published metrics, per subset and attribute;
4. ``dad3d predict``: the public-domain photos that installed packages ship
   (scikit-image's ``astronaut.png``, matplotlib's ``grace_hopper.jpg``);
5. ``DIR/report.html``: the tables, the plots, a sample sheet and the overlays
   (``DIR/demo.json``: the same in machine-readable form).

Each step calls the library as the command it names would, with that command's
defaults (the step's line shows the equivalent command); the report is written
from the results themselves.
"""

from __future__ import annotations

import argparse
import html
import json
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..extras import require
from ._args import check_output_folder, int_at_least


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


class _Steps:
    """Times the demo's steps; each is logged with the ``dad3d`` command that does the same."""

    def __init__(self) -> None:
        self.log: list[dict[str, Any]] = []

    @contextmanager
    def __call__(self, title: str, argv: list[str]) -> Iterator[None]:
        command = "dad3d " + " ".join(argv)
        print(f"\n== {title}: {command}", flush=True)
        t = time.perf_counter()
        yield
        self.log.append(
            {"step": title, "command": command, "seconds": time.perf_counter() - t, "rc": 0}
        )


def _score(
    data: Path, sub: Path, bench: Path, workers: int, assets: Any, name: str
) -> tuple[Any, list[Path]]:
    """Score ``sub`` on the test split with the topology of ``assets`` (the open model's,
    ``name``), as ``dad3d benchmark score --strict`` does; write the report files into
    ``bench``. Returns the result and the files written."""
    from ..benchmark import Topology, load_submission, make_ground_truth, score
    from ..benchmark.io import ground_truth_from_entries
    from ..benchmark.report import summary, write_report

    check_output_folder(bench)
    topo = Topology.from_assets(assets, name)
    entries = make_ground_truth(data, "test", with_attributes=True)
    gt = ground_truth_from_entries(entries, data)
    res = score(
        gt,
        load_submission(sub),
        topo,
        strict=True,
        zn_curve=True,
        workers=workers,
        source=str(sub),
        progress=True,
    )
    paths = write_report(res, bench)
    print(summary(res))
    for p in paths:
        print(f"wrote {p}")
    return res, paths


def _predict_photos(predictor: Any, photos: list[Path], out: Path) -> dict[str, Any]:
    """Each photo's prediction written into ``out`` (JSON, meshes, overlay), as
    ``dad3d predict`` does; returns their JSON by file name."""
    from ..data.images import load_rgb
    from ..inference.outputs import write_prediction

    check_output_folder(out)
    images = [load_rgb(p) for p in photos]
    results = predictor.predict_many(images, None, [str(p) for p in photos])
    found = {}
    for photo, image, res in zip(photos, images, results, strict=True):
        write_prediction(res, image, out, photo.stem, predictor.faces)
        found[photo.name] = res.to_json()
        if not res.heads:
            print(f"{photo}: no face found (empty 'heads' written)")
    print(f"wrote {len(photos)} predictions to {out}")
    return found


def run(args: argparse.Namespace) -> int:
    require("synth", "dad3d demo")
    out: Path = args.out
    if (out / "report.html").exists() and not args.overwrite:
        raise InputError(
            f"{out}: holds an earlier demo (report.html); use --overwrite or another --out"
        )
    from ..headmodel import assets_from_model, load_head_model
    from ..inference import Predictor, RetinaFaceDetector, resolve_checkpoint
    from ..inference.dataset import predict_dataset, write_submission
    from ..model.checkpoint import load_model as load_checkpoint
    from ..render.dataset_sheet import dataset_sheet
    from ..synth import SynthConfig, synthesize

    out.mkdir(parents=True, exist_ok=True)
    data, sub = out / "data", out / "submission.json"
    bench, pred, sheet = out / "benchmark", out / "photos_out", out / "sample_sheet.png"
    ckpt = ["--checkpoint", args.checkpoint] if args.checkpoint else []
    step = _Steps()
    t0 = time.perf_counter()
    with step(
        "synthesise",
        ["synth", "--out", str(data), "--test", str(args.test), "--seed", str(args.seed),
         "--workers", str(args.workers), "--overwrite", "--no-progress"],
    ):  # fmt: skip
        # the defaults of dad3d synth: portrait style, 384 x 384, antialias 2, open model
        cfg = SynthConfig(seed=args.seed, style="portrait")
        files = synthesize(
            data, {"test": args.test}, cfg, workers=args.workers, overwrite=True, progress=False
        )
        for path in files.values():
            print(f"wrote {path} ({args.test} samples)")
    with step(
        "sample sheet",
        ["dataset", "sheet", str(data), "--split", "test", "--out", str(sheet)],
    ):
        head = load_head_model("open")
        assets = assets_from_model(head)
        print(f"wrote {dataset_sheet(data, 'test', assets, sheet)}")
    with step(
        "predict the test split",
        ["predict-dataset", *ckpt, "--dataset", str(data), "--split", "test", "--out", str(sub)],
    ):  # fmt: skip
        module = load_checkpoint(resolve_checkpoint(args.checkpoint))
        predictions = predict_dataset(module, data, "test", progress=True)
        write_submission(predictions, sub)
        print(f"wrote {sub} ({len(predictions)} predictions)")
    with step(
        "score",
        ["benchmark", "score", "--dataset", str(data), "--split", "test", "--submission",
         str(sub), "--head-model", "open", "--strict", "--out", str(bench),
         "--workers", str(args.workers)],
    ):  # fmt: skip
        res, bench_files = _score(data, sub, bench, args.workers, assets, head.name)
    photos = sample_photos(out / "photos")
    with step(
        "predict on photos",
        ["predict", *map(str, photos), *ckpt, "--out", str(pred), "--no-progress"],
    ):  # fmt: skip
        # the same module as the test split: dad3d predict's defaults otherwise, but the
        # torch network (a just-trained module is not worth an ONNX export into the cache)
        predictor = Predictor(
            module,
            detector=RetinaFaceDetector(score_threshold=0.8),
            backend="torch",
            device="cpu",
            torch_threads=1,  # the command owns its process: torch on one thread
        )
        found = _predict_photos(predictor, photos, pred)
    total = time.perf_counter() - t0
    plots = sorted(p for p in bench_files if p.suffix == ".png")
    report = write_html(out, res, plots, pred, photos, found, step.log, total, args)
    summary = {
        "model": args.checkpoint or "default",
        "test_images": args.test,
        "seed": args.seed,
        "seconds": total,
        "steps": step.log,
        "benchmark": res.to_json()["overall"],
        "photos": found,
    }
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(f"\nwrote {report} and {out / 'demo.json'} ({total:.0f} s in all)")
    return 0


def write_html(
    out: Path,
    res: Any,
    plots: list[Path],
    pred: Path,
    photos: list[Path],
    found: dict[str, Any],
    log: list[dict[str, Any]],
    total: float,
    args: argparse.Namespace,
) -> Path:
    """``out/report.html`` from the benchmark result ``res`` and its ``plots``, the
    photos' predictions ``found`` (their JSON by file name, overlays in ``pred``) and
    the steps' ``log``; the sample sheet is ``out/sample_sheet.png``."""
    from .. import __version__
    from ..benchmark.report import html as report_html
    from ..inference import DEFAULT_MODEL_LABEL

    def rel(p: Path) -> str:
        return html.escape(str(p.relative_to(out)))

    model = args.checkpoint or f"the shipped default model ({DEFAULT_MODEL_LABEL})"
    tables = report_html(res, top_level=2)
    figures = "".join(
        f'<figure><img src="{rel(p)}"><figcaption>{html.escape(p.stem)}</figcaption></figure>'
        for p in plots
    )
    photo_parts = []
    for ph in photos:
        heads = found[ph.name]["heads"]
        lines = [f"{len(heads)} head(s)"]
        for k, h in enumerate(heads):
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
{figures}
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
