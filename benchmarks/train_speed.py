"""Training-step speed of a preset on the CPU: images/s, with and without channels-last memory.

Usage: python benchmarks/train_speed.py [--config configs/mobile.yaml] [--batch 32] [--steps 5]

One step = the network forward, the head-model decode, a loss over every
output and Adam's update, on random inputs of the preset's size (so data
loading is excluded: it is what ``data.cache`` removes). The median of
``--steps`` steps after one warm-up step is reported for each memory format.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from dad3dheads.model import decode
from dad3dheads.train import DAD3DLightning, load_config


def _stepper(module, net, opt, x):
    S = x.shape[-1]

    def step() -> None:
        out = net(x)
        _, crop, _ = decode(out.params, module.spec, module.layer, S)
        loss = crop.mean() + out.landmarks.mean() + out.heatmaps.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/mobile.yaml")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=5)
    args = ap.parse_args()
    torch.manual_seed(0)
    cfg = load_config(args.config, ["model.pretrained=none"])
    S = cfg.model.image_size
    print(f"{args.config}: {cfg.model.encoder} at {S} px, batch {args.batch}, "
          f"torch threads {torch.get_num_threads()}")  # fmt: skip
    for fmt in (torch.contiguous_format, torch.channels_last):
        module = DAD3DLightning(cfg.to_dict())
        net = module.net.to(memory_format=fmt).train()
        opt = torch.optim.Adam(net.parameters(), 1e-4)
        x = torch.randn(args.batch, 3, S, S).contiguous(memory_format=fmt)

        step = _stepper(module, net, opt, x)
        step()
        times = []
        for _ in range(args.steps):
            t = time.perf_counter()
            step()
            times.append(time.perf_counter() - t)
        name = "channels-last" if fmt is torch.channels_last else "contiguous"
        print(f"{name:>14}: {args.batch / statistics.median(times):6.1f} images/s")


if __name__ == "__main__":
    main()
