"""Carry a trained checkpoint to another crop size, the heads' pooling grid folded exactly.

    python tools/resize_network.py src/dad3dheads/inference/data/mobile_real.pt --size 96 \
        --out init96.pt

Writes a slim checkpoint whose network, on crops of ``--size``, computes what the source
network computes on them (``dad3dheads.model.resize``), and prints the largest difference
of the two on random crops. Train from it with ``model.init_from=init96.pt
model.image_size=96`` and the printed ``model.pool_grid``.
"""

from __future__ import annotations

import argparse

import torch

from dad3dheads.model.checkpoint import load_model
from dad3dheads.model.resize import write_resized


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--size", type=int, required=True, help="crop side in pixels")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    resized = write_resized(args.checkpoint, args.size, args.out)
    source = load_model(args.checkpoint)
    x = torch.randn(4, 3, args.size, args.size, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        a, b = source.run(x), resized.run(x)
    diff = float((a.vertices - b.vertices).abs().max())
    print(
        f"wrote {args.out}: image_size {resized.cfg.image_size}, pool_grid "
        f"{resized.cfg.pool_grid}; largest vertex difference from the source at this size "
        f"{diff:.2e} crop px"
    )


if __name__ == "__main__":
    main()
