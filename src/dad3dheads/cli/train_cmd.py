"""``dad3d train --config FILE [section.key=value ...]``."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from ..extras import require


def register(sub: Any) -> None:
    p = sub.add_parser(
        "train",
        help="train DAD-3DNet (Lightning): one YAML config per experiment, dotted overrides",
        description="Example: dad3d train --config configs/mobile.yaml trainer.max_epochs=5",
    )
    p.add_argument("--config", type=Path, help="YAML experiment config (defaults otherwise)")
    p.add_argument(
        "overrides",
        nargs="*",
        help="section.key=value settings over the config's (anywhere on the line)",
    )
    p.add_argument("--resume", help="a checkpoint of this run (last.ckpt) to continue from")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    require("train", "dad3d train")
    from ..train import fit, load_config

    cfg = load_config(args.config, args.overrides)
    best = fit(cfg, resume=args.resume, progress=not args.no_progress)
    if os.environ.get("LOCAL_RANK", "0") == "0" and os.environ.get("NODE_RANK", "0") == "0":
        print(f"best checkpoint: {best}")  # once, not by every DDP process
    return 0
