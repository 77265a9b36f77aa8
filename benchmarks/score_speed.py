"""Scoring speed against a bare orjson parse of the same files, and the .npz path.

Usage: python benchmarks/score_speed.py [--samples 2746] [--keep DIR] [--repeat N]
                                        [--compare-lists] [--json-only]

Builds a GT file and a noisy submission for ``--samples`` heads of the open
model (4,570 vertices each; the test set has 2,746 images), then times, in
the same run: (1) ``orjson.loads`` of both files (the floor issue 28 measures
against; also with the cyclic GC paused, as the scorer reads them, and
``msgspec.json.decode`` GC-paused where msgspec is importable), (2) the
full JSON scoring (read + validate + all metrics, 2 worker processes, as
``dad3d benchmark score`` does on 2 cores), (3) the same with the compact
``.npz`` files, and (4) the per-sample time of a naive port of the published
evaluator (its full N x N Z_n matrix and per-vertex Python loops) on a few
samples, extrapolated. Each phase reports the peak memory of this process and
its children together (proportional set size: pages shared after a fork count
once) and how far it rose above the phase's start. ``--repeat N`` times the
parses and the JSON scoring N times, alternating, and reports the median of
each, and the fastest (on a shared machine, what others run slows some rounds;
each round prints the load average). ``--compare-lists`` also scores the
submission as parsed (nested lists, as before issue 28) and checks that every
per-sample metric is bit for bit the same. ``--keep DIR`` writes the files
there, and a later run with the same ``--keep`` and ``--samples`` reuses them.
``--json-only`` leaves out (3) and (4).
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import tempfile
import threading
import time
from collections.abc import Callable
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import torch

from dad3dheads.benchmark import (
    Topology,
    load_ground_truth,
    load_submission,
    save_ground_truth_npz,
    save_submission_npz,
    score,
)
from dad3dheads.benchmark.metrics import project_points
from dad3dheads.geometry import axis_angle_to_matrix
from dad3dheads.headmodel import HeadModelLayer, assets_from_model, load_head_model


def build(n: int, topo: Topology, folder: Path) -> tuple[Path, Path]:
    model = load_head_model("open")
    layer = HeadModelLayer(model, dtype=torch.float64)
    rng = np.random.default_rng(0)
    gt, sub = [], {}
    H = 1080.0
    P = np.array(
        [[1500, 0, -960, 0], [0, 1500, -(H - 540), 0], [0, 0, -1.002, -0.02], [0, 0, -1, 0]]
    )
    for start in range(0, n, 64):
        b = min(64, n - start)
        with torch.no_grad():
            verts = layer(shape=torch.tensor(rng.normal(0, 1, (b, 50)))).vertices.numpy()
        for k in range(b):
            i = start + k
            v = verts[k]
            mv = np.eye(4)
            mv[:3, :3] = axis_angle_to_matrix(torch.tensor(rng.normal(0, 0.4, 3))).numpy()
            mv[:3, 3] = [rng.normal(0, 0.05), rng.normal(0, 0.05), -0.9]
            gid = f"{i:06d}"
            gt.append(
                {
                    "id": gid,
                    "bbox": [800.0, 380.0, 320.0, 330.0],
                    "vertices": v.tolist(),
                    "model_view_matrix": mv.tolist(),
                    "projection_matrix": P.tolist(),
                    "image_height": H,
                    "attributes": {"pose": ["front", "sided", "atypical"][i % 3]},
                }
            )
            h = np.concatenate([v, np.ones((len(v), 1))], 1)
            pv = -(h @ mv.T)[:, :3] + rng.normal(0, 0.003, v.shape)
            sub[gid] = {
                "68_landmarks_2d": (
                    project_points(topo.landmarks68(v), mv, P, H) + rng.normal(0, 3, (68, 2))
                ).tolist(),
                "N_landmarks_3d": pv.tolist(),
                "7_landmarks_3d": topo.keypoints7(pv).tolist(),
                "rotation_matrix": (np.diag([1.0, -1, -1]) @ mv[:3, :3]).tolist(),
            }
    gt_path, sub_path = folder / "gt.json", folder / "sub.json"
    gt_path.write_bytes(orjson.dumps(gt))
    sub_path.write_bytes(orjson.dumps(sub))
    return gt_path, sub_path


def tree_pss() -> int:
    """Bytes: the proportional set size of this process and its children (a forked
    child's pages shared with its parent count once between them)."""
    me = os.getpid()
    pids = [me]
    for task in Path(f"/proc/{me}/task").iterdir():
        with suppress(OSError):
            pids += [int(p) for p in (task / "children").read_text().split()]
    total = 0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/smaps_rollup") as f:
                total += next(int(line.split()[1]) for line in f if line.startswith("Pss:"))
        except (OSError, StopIteration):
            pass  # a child that just ended
    return total * 1024


@dataclass
class Phase:
    """One timed call: its result, wall time (s), peak memory and start memory (GB)."""

    out: Any
    wall: float
    peak: float
    start: float

    def memory(self) -> str:
        return f"peak {self.peak:.2f} GB, +{self.peak - self.start:.2f} GB"


def measured(fn: Callable[[], Any]) -> Phase:
    """``fn()`` timed, with the peak :func:`tree_pss` meanwhile (sampled 5 times a
    second: ~1 % of a core)."""
    start = tree_pss()
    peak, done = [start], threading.Event()

    def sample() -> None:
        while not done.wait(0.2):
            peak[0] = max(peak[0], tree_pss())

    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    t = time.perf_counter()
    try:
        out = fn()
    finally:
        wall = time.perf_counter() - t
        done.set()
        watcher.join()
    return Phase(out, wall, max(peak[0], tree_pss()) / 1e9, start / 1e9)


def bare_parse(paths: tuple[Path, ...], gc_on: bool = True, loads: Any = orjson.loads) -> None:
    """``loads`` of each file (read included, the values freed at once)."""
    if not gc_on:
        gc.disable()
    try:
        for p in paths:
            loads(p.read_bytes())
    finally:
        gc.enable()


def msgspec_loads() -> Any:
    """``msgspec.json.decode``, or ``None`` where msgspec is not importable (it is no
    dependency of the project: install it beside to compare)."""
    try:
        import msgspec
    except ImportError:
        return None
    return msgspec.json.decode


def naive_published(gt, entry, topo) -> None:
    """The published per-sample work: full cdist + argsort and per-pair Python loops for Z5,
    per-vertex alignment loop for Chamfer (brute-force nearest neighbours)."""
    v = np.asarray(gt.vertices, np.float32)
    homo = np.concatenate([v, np.ones_like(v[:, :1])], -1)
    world = (gt.model_view.astype(np.float32) @ homo.T).T[:, :3]
    g = torch.tensor(world[topo.head_indices] * -1)
    p = torch.tensor(np.asarray(entry["N_landmarks_3d"], np.float32)[topo.head_indices])
    order = torch.argsort(torch.cdist(g, g), dim=0)[:, 1:6]
    acc = torch.zeros(len(g), 5)
    for i in range(len(g)):
        for j in range(5):
            acc[i, j] = (g[i, 2] >= g[order[i, j], 2]) == (p[i, 2] >= p[order[i, j], 2])
    pred = np.asarray(entry["N_landmarks_3d"], np.float32)
    aligned = np.array([1.0 * np.dot(x, np.eye(3)) for x in pred], np.float32)
    torch.cdist(torch.tensor(world[topo.face_indices]), torch.tensor(aligned)).min(1)


def time_json(gt_path: Path, sub_path: Path, topo: Topology, repeat: int) -> dict[str, list[Phase]]:
    """``repeat`` rounds of the bare parse, the GC-paused parse (orjson, and msgspec where
    importable) and the JSON scoring, alternating; each round's times printed."""
    paths = (gt_path, sub_path)
    runs: dict[str, Callable[[], Any]] = {
        "parse": lambda: bare_parse(paths),
        "parse_nogc": lambda: bare_parse(paths, gc_on=False),
        "json": lambda: score(
            load_ground_truth(gt_path), load_submission(sub_path), topo, workers=2
        ),
    }
    if (decode := msgspec_loads()) is not None:
        runs["msgspec_nogc"] = lambda: bare_parse(paths, gc_on=False, loads=decode)
    rounds: dict[str, list[Phase]] = {name: [] for name in runs}
    for k in range(repeat):
        for name, run in runs.items():
            rounds[name].append(measured(run))
        times = {name: phases[-1].wall for name, phases in rounds.items()}
        also = ""
        if "msgspec_nogc" in times:
            also = f", msgspec GC paused {times['msgspec_nogc']:.1f} s"
        print(
            f"round {k + 1}: parse {times['parse']:.1f} s, GC paused {times['parse_nogc']:.1f} s"
            f"{also}, score (JSON) {times['json']:.1f} s = {times['json'] / times['parse']:.2f} x; "
            f"load average {os.getloadavg()[0]:.2f}",
            flush=True,
        )
    return rounds


def median(phases: list[Phase]) -> float:
    return statistics.median(p.wall for p in phases)


def time_npz(folder: Path, gt_path: Path, sub_path: Path, topo: Topology) -> Phase:
    """The scoring from the ``.npz`` forms (written from the JSON files first)."""
    gt_npz, sub_npz = folder / "gt.npz", folder / "sub.npz"
    save_ground_truth_npz(load_ground_truth(gt_path), gt_npz)
    save_submission_npz(load_submission(sub_path), sub_npz)
    return measured(
        lambda: score(load_ground_truth(gt_npz), load_submission(sub_npz), topo, workers=2)
    )


def same_as_lists(gt_path: Path, sub_path: Path, topo: Topology, res: Any) -> bool:
    """Whether scoring the submission as parsed (nested lists) gives ``res`` bit for bit."""
    ref = score(load_ground_truth(gt_path), orjson.loads(sub_path.read_bytes()), topo, workers=2)
    return bool(ref.per_sample == res.per_sample and ref.to_json() == res.to_json())


def time_naive(gt_npz: Path, sub_path: Path, topo: Topology) -> float:
    """Seconds per sample of :func:`naive_published` (3 samples)."""
    gts = load_ground_truth(gt_npz)[:3]
    subs = orjson.loads(sub_path.read_bytes())
    t = time.perf_counter()
    for g in gts:
        naive_published(g, subs[g.id], topo)
    return (time.perf_counter() - t) / len(gts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2746)
    ap.add_argument("--keep", type=Path)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--compare-lists", action="store_true")
    ap.add_argument("--json-only", action="store_true")
    args = ap.parse_args()
    topo = Topology.from_assets(assets_from_model(load_head_model("open")), "open")
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        marker = folder / "samples.txt"
        gt_path, sub_path = folder / "gt.json", folder / "sub.json"
        if not (marker.exists() and marker.read_text() == str(args.samples) and sub_path.exists()):
            gt_path, sub_path = build(args.samples, topo, folder)
            marker.write_text(str(args.samples))
        size = (gt_path.stat().st_size + sub_path.stat().st_size) / 1e9
        print(
            f"{args.samples} samples; GT + submission JSON {size:.2f} GB (ready in "
            f"{time.perf_counter() - t:.0f} s); load average {os.getloadavg()[0]:.2f}",
            flush=True,
        )
        rounds = time_json(gt_path, sub_path, topo, max(1, args.repeat))
        npz = naive = same = None
        full = min(rounds["json"], key=lambda p: p.wall)
        if not args.json_only:
            npz = time_npz(folder, gt_path, sub_path, topo)
            naive = time_naive(folder / "gt.npz", sub_path, topo)
        if args.compare_lists:
            same = same_as_lists(gt_path, sub_path, topo, full.out)
    parse, nogc, js = (median(rounds[n]) for n in ("parse", "parse_nogc", "json"))
    fastest = {name: min(p.wall for p in phases) for name, phases in rounds.items()}
    print(f"medians of {len(rounds['json'])} rounds (fastest in brackets):")
    print(f"bare orjson parse of both files: {parse:6.1f} s [{fastest['parse']:.1f}]")
    print(f"  the same with the GC paused:   {nogc:6.1f} s [{fastest['parse_nogc']:.1f}]")
    if "msgspec_nogc" in rounds:
        ms = median(rounds["msgspec_nogc"])
        print(f"  msgspec, GC paused:            {ms:6.1f} s [{fastest['msgspec_nogc']:.1f}]")
    print(
        f"dad3d score (JSON):              {js:6.1f} s [{fastest['json']:.1f}] = "
        f"{js / parse:.2f} x the parse, {js / nogc:.2f} x the GC-paused one  "
        f"(fastest round: {full.memory()}; the bare parse: {rounds['parse'][0].memory()})"
    )
    if npz is not None and naive is not None:
        print(f"dad3d score (.npz):              {npz.wall:6.1f} s  ({npz.memory()})")
        print(
            f"naive published-style loop:      {naive:6.2f} s per sample "
            f"(~{naive * args.samples / 60:.0f} min for {args.samples})"
        )
        agree = all(
            abs((full.out.overall[k] or 0) - (npz.out.overall[k] or 0)) < 1e-4
            for k in full.out.overall
        )
        print(f"check: JSON and .npz overall agree: {agree}")
    if same is not None:
        print(f"check: JSON scores bit for bit those of the parsed lists: {same}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
