"""Copy a trained checkpoint into the package as the default model (slim: weights + config).

    python tools/ship_default_model.py runs/mobile_synth_v3/checkpoints/best.ckpt

Writes ``src/dad3dheads/inference/data/mobile_synth.pt`` with the label of
``dad3dheads.inference.default_model`` (trained on synthetic data only) and
prints its size and the epoch it came from.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dad3dheads.inference.default_model import DEFAULT_MODEL_FILE, DEFAULT_MODEL_LABEL
from dad3dheads.train.predict import export_model, load_checkpoint

TARGET = Path(__file__).resolve().parents[1] / "src/dad3dheads/inference/data" / DEFAULT_MODEL_FILE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--out", type=Path, default=TARGET)
    args = ap.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    path = export_model(args.checkpoint, args.out, DEFAULT_MODEL_LABEL)
    module = load_checkpoint(path)  # loads back, head-model hash checked
    print(f"wrote {path}: {path.stat().st_size / 2**20:.2f} MiB; label {module.checkpoint_label!r}")


if __name__ == "__main__":
    main()
