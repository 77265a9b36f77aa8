"""How fast would a network be: untrained candidates of the ``mobile`` preset, exported to
ONNX (with the head-model layer, as ``dad3d export onnx``) and timed in onnxruntime.

Usage: python benchmarks/network_candidates.py [--rounds 8]

The speed of a network does not depend on its weights, so this times shapes before any
training: each candidate is the shipped models' configuration with some settings changed
(the crop size, the pooling grid, the encoder's width, the number of shape components),
randomly initialised. Milliseconds per face at batch 1 (40 calls in a row) and 32 (3 calls),
best and median of ``--rounds`` rounds taken in turn over all candidates, so that load
from other processes falls on all alike. Issue 28 chose the 96 px network with a 3 x 3
grid from this table (docs/experiments.md).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

from _session_rounds import cells, heading, load_average, time_rounds

#: the shipped models' network (configs/mobile.yaml), every candidate's base
BASE: dict[str, Any] = {
    "encoder": "mobilenetv2_100",
    "image_size": 128,
    "feature_size": 64,
    "bifpn_blocks": 1,
    "rotation_frame": "view",
    "heatmap_prior": 0.01,
    "pool_grid": 4,
    "head_dropout": 0.0,
    "rotation_head": True,
}
CANDIDATES: dict[str, dict[str, Any]] = {
    "default: MobileNetV2 at 128 px, 4 x 4 grid": {},
    "96 px (the 4 x 4 grid over a 3 x 3 map)": {"image_size": 96},
    "96 px, 3 x 3 grid": {"image_size": 96, "pool_grid": 3},
    "96 px, 3 x 3 grid, 60 shape components": {"image_size": 96, "pool_grid": 3, "num_shape": 60},
    "80 px": {"image_size": 80},
    "MobileNetV2 x0.5 at 112 px": {"encoder": "mobilenetv2_050", "image_size": 112},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=8)
    args = ap.parse_args()
    import onnxruntime as ort

    from dad3dheads.inference.onnx_backend import session_options
    from dad3dheads.model.checkpoint import head_model_and_assets
    from dad3dheads.model.config import ModelConfig
    from dad3dheads.model.onnx_export import export_onnx
    from dad3dheads.model.regressor import HeadRegressor

    load_before = load_average()
    sessions: dict[str, tuple[Any, int, int]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, change) in enumerate(CANDIDATES.items()):
            cfg = ModelConfig(**{**BASE, **change})
            data, assets = head_model_and_assets(cfg)
            model = HeadRegressor(cfg, data, assets).eval()
            params = sum(p.numel() for p in model.net.parameters())
            path = Path(tmp) / f"{i}.onnx"
            export_onnx(model, path)
            session = ort.InferenceSession(
                str(path), session_options(None), providers=["CPUExecutionProvider"]
            )
            sessions[name] = (session, cfg.image_size, params)
        times = time_rounds({k: v[:2] for k, v in sessions.items()}, args.rounds)
    print(heading(args.rounds, load_before))
    print("| candidate | params | batch 1 | batch 32 |\n|---|---|---|---|")
    for name, t in times.items():
        print(f"| {name} | {sessions[name][2] / 1e6:.2f} M | {' | '.join(cells(t))} |")


if __name__ == "__main__":
    main()
