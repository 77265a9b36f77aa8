"""Forward time of the head-model layer against smplx's LBS, on the CPU.

Usage: python benchmarks/headmodel_speed.py [--repeats 20] [--batches 1 64 256]

A random FLAME-sized model (5023 vertices, 300 shape + 100 expression
components, 36 pose correctives, 5 joints) is evaluated by both
implementations on the same float32 inputs (all five joints posed). Both
are timed in the same run, interleaved, and the median of ``--repeats`` runs
is reported with the ratio smplx / ours (above 1: we are faster).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from smplx.lbs import lbs as smplx_lbs

from dad3dheads.headmodel import HeadModelData, HeadModelLayer


def random_model(seed: int = 0, V: int = 5023) -> HeadModelData:
    rng = np.random.default_rng(seed)
    jreg = np.zeros((5, V))
    for j in range(5):
        jreg[j, rng.choice(V, 30, replace=False)] = 1.0 / 30
    return HeadModelData(
        name="random-flame-sized",
        v_template=rng.normal(size=(V, 3)) * 0.1,
        shapedirs=rng.normal(size=(V, 3, 300)) * 1e-3,
        exprdirs=rng.normal(size=(V, 3, 100)) * 1e-3,
        posedirs=rng.normal(size=(V, 3, 36)) * 1e-3,
        j_regressor=jreg,
        lbs_weights=rng.dirichlet(np.full(5, 0.3), size=V),
        parents=np.array([-1, 0, 1, 1, 1]),
        faces=rng.integers(0, V, size=(9976, 3)),
    )


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 256])
    args = parser.parse_args()
    data = random_model()
    layer = HeadModelLayer(data, num_shape=300, num_expression=100)
    f32 = torch.float32
    shapedirs = torch.as_tensor(np.concatenate([data.shapedirs, data.exprdirs], 2), dtype=f32)
    posedirs = torch.as_tensor(data.posedirs.reshape(-1, 36).T.copy(), dtype=f32)
    jreg = torch.as_tensor(data.j_regressor, dtype=f32)
    weights = torch.as_tensor(data.lbs_weights, dtype=f32)
    parents = torch.as_tensor(data.parents)
    template = torch.as_tensor(data.v_template, dtype=f32)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, float32, CPU")
    print(f"{'B':>5} {'ours ms':>10} {'smplx ms':>10} {'smplx/ours':>11} {'max |diff| m':>13}")
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for B in args.batches:
            betas = torch.randn(B, 400, generator=g)
            pose = torch.randn(B, 15, generator=g) * 0.3

            def ours(betas=betas, pose=pose):
                return layer(
                    shape=betas[:, :300],
                    expression=betas[:, 300:],
                    global_pose=pose[:, :3],
                    neck_pose=pose[:, 3:6],
                    jaw_pose=pose[:, 6:9],
                    eye_pose=pose[:, 9:],
                ).vertices

            def ref(betas=betas, pose=pose, B=B):
                v_t = template.unsqueeze(0).expand(B, -1, -1)
                return smplx_lbs(betas, pose, v_t, shapedirs, posedirs, jreg, parents, weights)[0]

            diff = (ours() - ref()).abs().max().item()
            t_ours, t_ref = [], []
            for _ in range(args.repeats):  # interleave so both see the same machine state
                t_ours.append(median_time(ours, 1))
                t_ref.append(median_time(ref, 1))
            mo, mr = statistics.median(t_ours), statistics.median(t_ref)
            print(f"{B:>5} {mo * 1e3:>10.2f} {mr * 1e3:>10.2f} {mr / mo:>11.2f} {diff:>13.2e}")


if __name__ == "__main__":
    main()
