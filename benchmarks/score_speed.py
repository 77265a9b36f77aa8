"""Scoring speed against a bare orjson parse of the same files, and the .npz path.

Usage: python benchmarks/score_speed.py [--samples 2746] [--keep DIR]

Builds a GT file and a noisy submission for ``--samples`` heads of the open
model (4,570 vertices each; the test set has 2,746 images), then times, in
the same run: (1) ``orjson.loads`` of both files (the floor), (2) the full
JSON scoring (parse + validate + all metrics, 2 worker processes, as
``dad3d benchmark score`` does on 2 cores), (3) the same with the compact
``.npz`` files, and (4) the per-sample time of a naive port of the published
evaluator (its full N x N Z_n matrix and per-vertex Python loops) on a few
samples, extrapolated.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2746)
    ap.add_argument("--keep", type=Path)
    args = ap.parse_args()
    topo = Topology.from_assets(assets_from_model(load_head_model("open")), "open")
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        gt_path, sub_path = build(args.samples, topo, folder)
        size = (gt_path.stat().st_size + sub_path.stat().st_size) / 1e9
        print(
            f"{args.samples} samples; GT + submission JSON {size:.2f} GB (built in "
            f"{time.perf_counter() - t:.0f} s)"
        )
        t = time.perf_counter()
        orjson.loads(gt_path.read_bytes())
        orjson.loads(sub_path.read_bytes())
        parse = time.perf_counter() - t
        t = time.perf_counter()
        res = score(load_ground_truth(gt_path), load_submission(sub_path), topo, workers=2)
        full = time.perf_counter() - t
        gt_npz, sub_npz = folder / "gt.npz", folder / "sub.npz"
        save_ground_truth_npz(load_ground_truth(gt_path), gt_npz)
        save_submission_npz(load_submission(sub_path), sub_npz)
        t = time.perf_counter()
        res_npz = score(load_ground_truth(gt_npz), load_submission(sub_npz), topo, workers=2)
        fast = time.perf_counter() - t
        gts = load_ground_truth(gt_npz)[:3]
        subs = load_submission(sub_path)
        t = time.perf_counter()
        for g in gts:
            naive_published(g, subs[g.id], topo)
        naive = (time.perf_counter() - t) / len(gts)
    print(f"bare orjson parse of both files: {parse:6.1f} s")
    print(f"dad3d score (JSON):              {full:6.1f} s  = {full / parse:.2f} x the parse")
    print(f"dad3d score (.npz):              {fast:6.1f} s")
    print(
        f"naive published-style loop:      {naive:6.2f} s per sample "
        f"(~{naive * args.samples / 60:.0f} min for {args.samples})"
    )
    print(
        f"check: JSON and .npz overall agree: "
        f"{all(abs((res.overall[k] or 0) - (res_npz.overall[k] or 0)) < 1e-4 for k in res.overall)}"
    )


if __name__ == "__main__":
    main()
