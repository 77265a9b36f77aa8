#!/usr/bin/env python
"""Build the open head model shipped as src/dad3dheads/openhead/data/openhead.npz.

Needs the build extra:  pip install -e ".[build-openhead]"   (anny==0.6.2)
The build code is tools/openhead_build/, beside this script: never shipped nor
imported at run time.

    python tools/build_openhead.py                       # the shipped build
    python tools/build_openhead.py --samples-per-group 8 --out /tmp/tiny.npz

Deterministic: fixed seed, fixed component signs, float64 while building;
the file records the input versions and a content hash (metadata.content_sha256).
The first run builds anny's cache (~1 min, ~3.5 GB RAM) in --cache-dir.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from openhead_build.anny_source import AnnySource, extract  # tools/openhead_build
from openhead_build.build import BuildSettings, build_model, content_hash

from dad3dheads.headmodel import save_npz
from dad3dheads.openhead import OPEN_MODEL_FILE


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--samples-per-group",
        type=int,
        default=600,
        help="identities per (age group, gender) cell (8 cells)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-shape", type=int, default=120)
    p.add_argument("--out", type=Path, default=OPEN_MODEL_FILE)
    p.add_argument(
        "--cache-dir",
        type=Path,
        default=Path.home() / ".cache" / "dad3dheads" / "anny-0.6.2-headfix",
    )
    p.add_argument(
        "--source-cache",
        type=Path,
        help="reuse / save stage 1 (anny's arrays) in this .npz (for iterating)",
    )
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    t0 = time.time()
    if args.source_cache and args.source_cache.is_file():
        src = AnnySource.load(args.source_cache)
    else:
        src = extract(args.samples_per_group, seed=args.seed, cache_dir=args.cache_dir)
        if args.source_cache:
            src.save(args.source_cache)
    logging.info("extracted %d identities in %.0f s", len(src.identity_vertices), time.time() - t0)
    num_shape = min(args.num_shape, len(src.identity_vertices) - 1)
    data, report = build_model(src, BuildSettings(num_shape=num_shape))
    meta = dict(data.metadata)
    meta["build"] = {
        "samples_per_group": args.samples_per_group,
        "seed": args.seed,
        "script": "tools/build_openhead.py",
    }
    meta["content_sha256"] = content_hash(data)
    data = replace(data, metadata=meta)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_npz(data, args.out, float_dtype=np.float32)
    logging.info(
        "wrote %s (%.1f MB) in %.0f s", args.out, args.out.stat().st_size / 1e6, time.time() - t0
    )
    print(
        json.dumps(
            {**report, "landmarks": meta["landmarks"], "content_sha256": meta["content_sha256"]},
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
