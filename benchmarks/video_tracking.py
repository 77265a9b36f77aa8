"""The video tracker on real faces turning: one id per clip, never two heads, pose errors.

Usage: python benchmarks/video_tracking.py --gt ../shared/real-faces/val/annotations.json
                                           [--count 8] [--fps 15] [--modes default,fast]

For each of ``--count`` photos taken evenly through the annotation file (real photos with
human 68-point landmarks, ``{"image", "landmarks_68"}`` records as ``dad3d dataset
import-landmarks`` writes or as ``../shared/real-faces/`` holds them; use a split the
model was not trained on), :func:`dad3dheads.synth.clip.turning_clip` turns the photo's
head through :data:`~dad3dheads.synth.clip.TURN_AND_NOD` (frontal -> both full profiles ->
down -> up -> a fast half turn) with its exact pose per frame, written as an H.264 clip;
then ``predict_video`` runs on it for each mode (``default``: ``Predictor.load()``;
``fast``: ``dad3d predict --fast``'s settings and model), with the tracker's defaults.

Per mode it prints: clips whose head got more than one track id, frames with two or more
heads, frames with none, the yaw MAE per band of the exact |yaw| (0-30, 30-60, 60-95
degrees), the pitch MAE, the smoothed yaw's jitter (std of the second difference) over
the exact pose's, and frames whose rotation was repaired (``pose_repaired``). Medians
over clips where said; the load average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

BANDS = ((0, 30), (30, 60), (60, 95))


def score(records: list[dict], pose: np.ndarray) -> dict[str, float]:
    """One clip's figures (module docstring) from its JSON Lines records."""
    counts = [len(r["heads"]) for r in records]
    ids = {h["track_id"] for r in records for h in r["heads"]}
    yaw = np.full(len(records), np.nan)
    pitch = np.full(len(records), np.nan)
    repaired = 0
    for r in records:
        if r["heads"]:
            h = r["heads"][0]
            yaw[r["frame"]], pitch[r["frame"]] = h["euler_deg"]["yaw"], h["euler_deg"]["pitch"]
            repaired += h.get("pose_repaired") is not None
    out = {
        "ids": len(ids),
        "multi": sum(c > 1 for c in counts),
        "none": sum(c == 0 for c in counts),
        "pitch": float(np.nanmean(np.abs(pitch - pose[:, 1]))),
        "repaired": repaired,
    }
    band = np.abs(pose[:, 0])
    for lo, hi in BANDS:
        m = (band >= lo) & (band < hi) & np.isfinite(yaw)
        out[f"yaw {lo}-{hi}"] = float(np.abs(yaw - pose[:, 0])[m].mean()) if m.any() else np.nan
    ok = np.isfinite(yaw)
    out["jitter"] = float(np.diff(yaw[ok], 2).std() / np.diff(pose[ok, 0], 2).std())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gt", type=Path, required=True, help="annotations JSON (image + 68 points)")
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--modes", default="default,fast")
    args = ap.parse_args()

    from dad3dheads.data.images import load_rgb
    from dad3dheads.inference import Predictor
    from dad3dheads.inference.predictor import FAST_SETTINGS
    from dad3dheads.synth.clip import turning_clip
    from dad3dheads.synth.profile import Profiler
    from dad3dheads.video import VideoOptions, VideoWriter, predict_video

    load_before = os.getloadavg()
    records = json.loads(args.gt.read_text())
    picks = np.linspace(0, len(records) - 1, args.count).round().astype(int)
    modes = [m.strip() for m in args.modes.split(",")]
    predictors = {
        "default": lambda: Predictor.load(),
        "fast": lambda: Predictor.load("fast", **FAST_SETTINGS),
    }
    loaded = {m: predictors[m]() for m in modes}
    profiler = Profiler()
    rows: dict[str, list[dict[str, float]]] = {m: [] for m in modes}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for n, k in enumerate(picks):
            rec = records[int(k)]
            image = load_rgb(args.gt.parent / rec["image"])
            pts = np.asarray(rec["landmarks_68"], np.float64)
            clip = turning_clip(image, pts, fps=args.fps, profiler=profiler, seed=n)
            path = Path(tmp) / f"clip{n}.mp4"
            with VideoWriter(path, clip.fps, (image.shape[1], image.shape[0])) as w:
                for f in clip.frames:
                    w.write(f)
            for m in modes:
                out = Path(tmp) / f"{m}{n}"
                predict_video(loaded[m], path, out, "clip", VideoOptions(progress=False))
                lines = (out / "clip.jsonl").read_text().splitlines()
                rows[m].append(score([json.loads(x) for x in lines], clip.pose_deg))
            print(f"clip {n + 1}/{len(picks)}: {rec['image']} ({len(clip.frames)} frames)")
    load_after = os.getloadavg()
    print(
        f"\n{len(picks)} real photos of {args.gt}, turned at {args.fps:g} frames/s; "
        f"{time.strftime('%Y-%m-%d %H:%M')}, {time.perf_counter() - t0:.0f} s; load average "
        f"{load_before[0]:.2f} before, {load_after[0]:.2f} after\n"
    )
    cols = [f"yaw {lo}-{hi}" for lo, hi in BANDS] + ["pitch", "jitter"]
    head = "| mode | clips with > 1 id | frames with > 1 head | frames with none | "
    print(head + " | ".join(f"{c} (median)" for c in cols) + " | repaired frames |")
    print("|---|---:|---:|---:|" + "---:|" * (len(cols) + 1))
    for m in modes:
        r = rows[m]
        med = [statistics.median(x[c] for x in r if np.isfinite(x[c])) for c in cols]
        print(
            f"| {m} | {sum(x['ids'] > 1 for x in r)} / {len(r)} | {sum(x['multi'] for x in r)} | "
            f"{sum(x['none'] for x in r)} | " + " | ".join(f"{v:.1f}" for v in med)
            + f" | {sum(x['repaired'] for x in r)} |"
        )  # fmt: skip


if __name__ == "__main__":
    main()
