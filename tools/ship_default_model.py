"""Copy a trained checkpoint into the package as a shipped model (slim: weights + config).

    python tools/ship_default_model.py runs/mobile_real_v1/checkpoints/best.ckpt
    python tools/ship_default_model.py runs/mobile_synth_v18/checkpoints/best.ckpt --name synthetic

Writes ``src/dad3dheads/inference/data/<file>`` of the shipped model ``--name``
(``dad3dheads.inference.default_model.MODELS``: ``default`` is trained on
300-W's research-only photos and says so in its label, ``synthetic`` on
synthetic data only) and prints its size and label. The config it carries keeps no
folder of this machine (``without_machine_paths``: absolute paths become file names); a
config that still holds one (a head model read from a file) is refused.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dad3dheads.inference.default_model import MODELS
from dad3dheads.model.checkpoint import export_model, machine_paths, read_checkpoint
from dad3dheads.model.checkpoint import load_model as load_checkpoint

DATA = Path(__file__).resolve().parents[1] / "src/dad3dheads/inference/data"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--name", choices=sorted(MODELS), default="default")
    ap.add_argument("--out", type=Path, help="default: the package's file for --name")
    args = ap.parse_args()
    file, label = MODELS[args.name]
    out = args.out or DATA / file
    out.parent.mkdir(parents=True, exist_ok=True)
    path = export_model(args.checkpoint, out, label)
    left = machine_paths(read_checkpoint(path)["dad3d"])
    if left:
        path.unlink()
        raise SystemExit(f"{args.checkpoint}: a shipped model names no machine's paths: {left}")
    module = load_checkpoint(path)  # loads back, head-model hash checked
    print(f"wrote {path}: {path.stat().st_size / 2**20:.2f} MiB; label {module.label!r}")


if __name__ == "__main__":
    main()
