"""Training-step speed of a preset on the CPU: images/s by memory format.

Usage: python benchmarks/train_speed.py [--config configs/mobile.yaml] [--batch 32] [--steps 5]
       [--compile] [--shapes 32x128,64x128,32x160 [--dataset ROOT [--split val]]]

One step = the network forward, the head-model decode, a loss over every
output and Adam's update, on random inputs of the preset's size (so data
loading is excluded: it is what ``data.cache`` removes). The median of
``--steps`` steps after one warm-up step is reported for each variant:
contiguous and channels-last (the encoder variants this once also timed,
folded batch norms and frozen early stages, were removed in dad3dheads 0.2:
docs/experiments.md, runs 15, 17 and 18); with ``--compile`` also channels-last
through ``torch.compile`` (its compile time is printed; the warm-up step
compiles). ``--shapes BxS,...`` instead compares channels-last steps at
other batch sizes B and image sizes S, reporting images/s and steps/s (what
a fixed time budget buys). With ``--dataset ROOT [--split val]`` the
``--shapes`` steps are whole training steps on that split's images,
preprocessed into memory as ``data.cache`` does: the batch augmentation,
normalisation and heatmaps, every loss of the config, the backward pass,
Adam and the moving average of the weights (what ``dad3d train`` runs per
step, without Lightning's own overhead). The variants take turns ``--rounds``
times, so that a machine whose speed drifts affects them alike; each round's
figure is printed.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from types import SimpleNamespace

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


def _build(config: str, overrides: list[str], batch: int, fmt, compiled: bool = False):
    """One variant's training step (warmed up once) and its resolved config."""
    cfg = load_config(config, ["model.pretrained=none", *overrides])
    S = cfg.model.image_size
    module = DAD3DLightning(cfg.to_dict())
    net = module.net.to(memory_format=fmt).train()
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], 1e-4)
    x = torch.randn(batch, 3, S, S).contiguous(memory_format=fmt)
    step = _stepper(module, torch.compile(net) if compiled else net, opt, x)
    t = time.perf_counter()
    step()
    if compiled:
        print(f"torch.compile: first step (compiling) {time.perf_counter() - t:.0f} s")
    return step, cfg


def _build_full(config: str, overrides: list[str], batch: int, root: str, split: str):
    """One whole training step on ``split`` of ``root`` (module docstring), warmed up once."""
    from dad3dheads.train.cache import CachedSplit
    from dad3dheads.train.datamodule import DAD3DDataModule
    from dad3dheads.train.ema import NetEMA

    over = ["model.pretrained=none", f"data.root={root}", "data.cache=true", *overrides]
    cfg = load_config(config, over)
    module = DAD3DLightning(cfg.to_dict()).train()
    data = DAD3DDataModule(cfg)
    data.trainer = SimpleNamespace(training=True, callbacks=[], current_epoch=0, max_epochs=1)
    cached = CachedSplit.build(data._dataset(split, False, normalize=False))  # in memory
    if len(cached) < batch:
        raise SystemExit(f"--dataset {root}: split {split!r} has {len(cached)} samples, "
                         f"fewer than a batch of {batch}")  # fmt: skip
    loader = torch.utils.data.DataLoader(cached, batch_size=batch, shuffle=True, drop_last=True)
    batches = itertools.cycle(loader)  # cycle keeps the first pass's batches: no reload cost
    opt = torch.optim.Adam([p for p in module.parameters() if p.requires_grad], cfg.optim.lr)
    ema = NetEMA(cfg.optim.ema_decay) if cfg.optim.ema_decay > 0 else None
    if ema is not None:  # its hooks use only the module
        ema.on_fit_start(None, module)  # type: ignore[arg-type]

    def step() -> None:
        b = data.on_after_batch_transfer(dict(next(batches)), 0)
        terms, *_ = module._losses(b)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        if ema is not None:
            ema.on_train_batch_end(None, module, None, b, 0)  # type: ignore[arg-type]

    step()
    return step


def _round_times(steps: dict, rounds: int, n: int) -> dict:
    """Per variant, the median step time (s) of each round; the variants take turns."""
    times: dict = {key: [] for key in steps}
    for _ in range(rounds):
        for key, step in steps.items():
            each = []
            for _ in range(n):
                t = time.perf_counter()
                step()
                each.append(time.perf_counter() - t)
            times[key].append(statistics.median(each))
    return times


def _parse_shapes(text: str) -> list[tuple[int, int]]:
    shapes = []
    for item in text.split(","):
        parts = item.strip().lower().split("x")
        if len(parts) != 2 or not all(p.isdigit() and int(p) > 0 for p in parts):
            raise SystemExit(f"--shapes: expected BATCHxSIZE items such as 32x128, got {item!r}")
        shapes.append((int(parts[0]), int(parts[1])))
    return shapes


def _compare_shapes(args: argparse.Namespace) -> None:
    cl = torch.channels_last
    steps = {}
    for batch, size in _parse_shapes(args.shapes):
        over = [f"model.image_size={size}"]
        if args.dataset:
            steps[batch, size] = _build_full(args.config, over, batch, args.dataset, args.split)
        else:
            steps[batch, size] = _build(args.config, over, batch, cl)[0]
    what = (
        f"whole training steps on {args.dataset} ({args.split})" if args.dataset else "bare steps"
    )
    print(f"{args.config}: channels-last, {what}, torch threads {torch.get_num_threads()}")
    for (batch, size), ts in _round_times(steps, args.rounds, args.steps).items():
        t = statistics.median(ts)
        rounds = " ".join(f"{batch / v:5.1f}" for v in ts)
        print(f"batch {batch:>3} at {size} px: {batch / t:6.1f} images/s, {60 / t:6.1f} steps/min "
              f"(images/s by round: {rounds})")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/mobile.yaml")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--compile", action="store_true", help="add a torch.compile variant")
    ap.add_argument("--shapes", help="channels-last steps at BATCHxSIZE, e.g. 32x128,64x160")
    ap.add_argument("--dataset", help="with --shapes: whole training steps on this dataset ROOT")
    ap.add_argument("--split", default="val", help="the --dataset split (default val)")
    args = ap.parse_args()
    if args.dataset and not args.shapes:
        ap.error("--dataset needs --shapes")
    torch.manual_seed(0)
    if args.shapes:
        _compare_shapes(args)
        return
    cl = torch.channels_last
    variants = {"contiguous": torch.contiguous_format, "channels-last": cl}  # memory formats
    if args.compile:
        variants["channels-last, torch.compile"] = cl
    steps = {}
    for name, fmt in variants.items():
        compiled = name.endswith("torch.compile")
        steps[name], cfg = _build(args.config, [], args.batch, fmt, compiled)
    print(f"{args.config}: {cfg.model.encoder} at {cfg.model.image_size} px, batch {args.batch}, "
          f"torch threads {torch.get_num_threads()}")  # fmt: skip
    for name, ts in _round_times(steps, args.rounds, args.steps).items():
        r = [args.batch / t for t in ts]
        each = " ".join(f"{v:5.1f}" for v in r)
        print(f"{name:>36}: {statistics.median(r):6.1f} images/s (rounds: {each})")


if __name__ == "__main__":
    main()
