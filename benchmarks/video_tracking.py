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

Per mode it prints, for the heads reported on the turning head (their box on its exact
head box; a photo's other faces are counted apart, as "other heads"): clips whose head
got more than one track id, frames with two or more heads on it, frames with none on it,
the yaw MAE per band of the exact |yaw| (0-30, 30-60, 60-95 degrees), the pitch MAE, the
smoothed yaw's jitter (std of the second difference) over the exact pose's, and frames
whose rotation was repaired (``pose_repaired``). Medians over clips where said; the load
average before and after.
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


def _on(head: dict, box: np.ndarray) -> bool:
    """Whether a reported head is the clip's turning head: its head box overlaps the exact
    one by 0.3, or its centre lies inside it (a photo may hold other faces)."""
    from dad3dheads.data.boxes import box_iou

    x, y, w, h = head["head_box"]
    cx, cy = x + w / 2, y + h / 2
    inside = box[0] <= cx <= box[0] + box[2] and box[1] <= cy <= box[1] + box[3]
    return inside or box_iou(tuple(head["head_box"]), tuple(box)) >= 0.3


def score(records: list[dict], pose: np.ndarray, boxes: np.ndarray) -> dict[str, float]:
    """One clip's figures (module docstring) from its JSON Lines records, for the heads on
    the clip's turning head (``boxes``: its exact head box per frame); heads elsewhere (a
    photo's other faces) are counted apart."""
    yaw = np.full(len(records), np.nan)
    pitch = np.full(len(records), np.nan)
    repaired, ids, multi, none, others = 0, set(), 0, 0, 0
    for r in records:
        on = [h for h in r["heads"] if _on(h, boxes[r["frame"]])]
        others += len(r["heads"]) - len(on)
        multi += len(on) > 1
        none += not on
        ids |= {h["track_id"] for h in on}
        if on:
            h = on[0]
            yaw[r["frame"]], pitch[r["frame"]] = h["euler_deg"]["yaw"], h["euler_deg"]["pitch"]
            repaired += h.get("pose_repaired") is not None
    out = {
        "ids": len(ids),
        "multi": multi,
        "none": none,
        "others": others,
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
                recs = [json.loads(x) for x in lines]
                rows[m].append(score(recs, clip.pose_deg, clip.head_boxes))
            print(f"clip {n + 1}/{len(picks)}: {rec['image']} ({len(clip.frames)} frames)")
    load_after = os.getloadavg()
    print(
        f"\n{len(picks)} real photos of {args.gt}, turned at {args.fps:g} frames/s; "
        f"{time.strftime('%Y-%m-%d %H:%M')}, {time.perf_counter() - t0:.0f} s; load average "
        f"{load_before[0]:.2f} before, {load_after[0]:.2f} after\n"
    )
    cols = [f"yaw {lo}-{hi}" for lo, hi in BANDS] + ["pitch", "jitter"]
    head = "| mode | clips with > 1 id | frames with > 1 head | frames with none | "
    print(head + " | ".join(f"{c} (median)" for c in cols) + " | repaired frames | other heads |")
    print("|---|---:|---:|---:|" + "---:|" * (len(cols) + 2))
    for m in modes:
        r = rows[m]
        med = [statistics.median(x[c] for x in r if np.isfinite(x[c])) for c in cols]
        print(
            f"| {m} | {sum(x['ids'] > 1 for x in r)} / {len(r)} | {sum(x['multi'] for x in r)} | "
            f"{sum(x['none'] for x in r)} | " + " | ".join(f"{v:.1f}" for v in med)
            + f" | {sum(x['repaired'] for x in r)} | {sum(x['others'] for x in r)} |"
        )  # fmt: skip


if __name__ == "__main__":
    main()
