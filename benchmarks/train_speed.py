"""Training-step speed of a preset on the CPU: images/s by memory format and encoder variant.

Usage: python benchmarks/train_speed.py [--config configs/mobile.yaml] [--batch 32] [--steps 5]
       [--compile]

One step = the network forward, the head-model decode, a loss over every
output and Adam's update, on random inputs of the preset's size (so data
loading is excluded: it is what ``data.cache`` removes). The median of
``--steps`` steps after one warm-up step is reported for each variant:
contiguous, channels-last, channels-last with the encoder's batch norms
folded (``model.fold_encoder_bn``, model/fold.py), and channels-last with
the encoder's first one or two feature stages frozen
(``model.freeze_encoder_stages``); with ``--compile`` also channels-last
through ``torch.compile`` (its compile time is printed; the warm-up step
compiles). The variants take turns ``--rounds``
times, so that a machine whose speed drifts affects them alike; each round's
figure is printed.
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
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--compile", action="store_true", help="add a torch.compile variant")
    args = ap.parse_args()
    torch.manual_seed(0)
    cl = torch.channels_last
    variants = {  # memory format, folded norms, frozen encoder stages
        "contiguous": (torch.contiguous_format, False, 0),
        "channels-last": (cl, False, 0),
        "channels-last, folded encoder norms": (cl, True, 0),
        "channels-last, stride-4 stage frozen": (cl, False, 1),
        "channels-last, stride-8 stages frozen": (cl, False, 2),
    }
    if args.compile:
        variants["channels-last, torch.compile"] = (cl, False, 0)
    steps, S = {}, 0
    for name, (fmt, fold, frozen) in variants.items():
        overrides = [f"model.fold_encoder_bn={str(fold).lower()}"]
        overrides += ["model.pretrained=none", f"model.freeze_encoder_stages={frozen}"]
        cfg = load_config(args.config, overrides)
        S = cfg.model.image_size
        module = DAD3DLightning(cfg.to_dict())
        net = module.net.to(memory_format=fmt).train()
        opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], 1e-4)
        x = torch.randn(args.batch, 3, S, S).contiguous(memory_format=fmt)
        compiled = name.endswith("torch.compile")
        steps[name] = _stepper(module, torch.compile(net) if compiled else net, opt, x)
        t = time.perf_counter()
        steps[name]()
        if compiled:
            print(f"torch.compile: first step (compiling) {time.perf_counter() - t:.0f} s")
    print(f"{args.config}: {cfg.model.encoder} at {S} px, batch {args.batch}, "
          f"torch threads {torch.get_num_threads()}")  # fmt: skip
    rates: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, step in steps.items():
            times = []
            for _ in range(args.steps):
                t = time.perf_counter()
                step()
                times.append(time.perf_counter() - t)
            rates[name].append(args.batch / statistics.median(times))
    for name, r in rates.items():
        each = " ".join(f"{v:5.1f}" for v in r)
        print(f"{name:>36}: {statistics.median(r):6.1f} images/s (rounds: {each})")


if __name__ == "__main__":
    main()
