"""Rendering speed of ``dad3dheads.render`` on the open head model, on the CPU.

Usage: python benchmarks/render_speed.py [--frames 200] [--size 256] [--cold] [--save out.png]

The open head model (4,570 vertices, 9,084 triangles, per-vertex skin colours)
is placed 0.6 m in front of a perspective camera whose focal length makes the
head about 70 % of the image height, and rendered at random small rotations
(yaw +-20 deg, pitch and roll +-10 deg, ``dad3d`` Euler convention) with the
default two lights. Reported: the time of the first call (numba compilation,
or loading the on-disk cache when an earlier run filled it; ``--cold`` uses a
fresh, empty cache so the first call really compiles), then images/s over
``--frames`` frames for antialias 1 and 2 (each frame includes posing the
vertices). The renderer runs on one thread.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import numpy as np

FLIP = np.diag([1.0, -1.0, -1.0])  # head-model space -> vision camera frame


def rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Vision-frame head rotation ``F Ry(yaw) Rx(pitch) Rz(roll)`` (radians)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return FLIP @ Ry @ Rx @ Rz


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--distance", type=float, default=0.6, help="metres")
    parser.add_argument("--cold", action="store_true", help="compile into an empty numba cache")
    parser.add_argument("--save", help="write the last antialias=2 frame to this PNG")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.cold:
        os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="numba-cold-")

    # imported after NUMBA_CACHE_DIR is set
    from dad3dheads.headmodel import load_head_model
    from dad3dheads.openhead.appearance import vertex_colors
    from dad3dheads.render import PerspectiveCamera, render_mesh

    m = load_head_model("open")
    colors = vertex_colors(m, tone=2)
    v_model = np.asarray(m.v_template, dtype=np.float64)
    centre = (v_model.min(0) + v_model.max(0)) / 2
    v_model = v_model - centre
    height = float(np.ptp(v_model[:, 1]))
    S = args.size
    f = 0.7 * S * args.distance / height
    cam = PerspectiveCamera(f, f, S / 2, S / 2, S, S)
    t = np.array([0.0, 0.0, args.distance])
    rng = np.random.default_rng(args.seed)
    angles = rng.uniform(-1, 1, size=(args.frames, 3)) * np.radians([20.0, 10.0, 10.0])
    rotations = [rotation(*a) for a in angles]
    print(
        f"open head: {len(v_model)} vertices, {len(m.faces)} triangles; "
        f"{S}x{S} image, focal {f:.1f} px, head {args.distance} m away"
    )

    t0 = time.perf_counter()
    first = render_mesh(v_model @ rotations[0].T + t, m.faces, cam, vertex_colors=colors)
    first_s = time.perf_counter() - t0
    cache = "empty cache (--cold)" if args.cold else "default numba cache"
    print(f"first call (compile or cache load, {cache}): {first_s:.2f} s")
    print(f"head covers {first.mask.mean() * 100:.1f} % of the image")

    last = first
    for aa in (1, 2):
        t1 = time.perf_counter()
        render_mesh(v_model @ rotations[0].T + t, m.faces, cam, vertex_colors=colors, antialias=aa)
        warm_ms = 1e3 * (time.perf_counter() - t1)
        times = []
        start = time.perf_counter()
        for R in rotations:
            t1 = time.perf_counter()
            last = render_mesh(v_model @ R.T + t, m.faces, cam, vertex_colors=colors, antialias=aa)
            times.append(time.perf_counter() - t1)
        total = time.perf_counter() - start
        print(
            f"antialias={aa}: {args.frames / total:7.1f} images/s "
            f"(mean {1e3 * total / args.frames:.2f} ms, median "
            f"{1e3 * statistics.median(times):.2f} ms, max {1e3 * max(times):.2f} ms per frame; "
            f"untimed warm-up call {warm_ms:.0f} ms)"
        )
    if args.save:
        from PIL import Image

        Image.fromarray(np.round(last.image * 255).astype(np.uint8)).save(args.save)
        print(f"saved {args.save}")


if __name__ == "__main__":
    main()
