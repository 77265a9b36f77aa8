"""Join DAD-3DHeads-format datasets into one, by links: one split from several roots.

    python tools/merge_datasets.py --out /work/data/portrait24k --split train \\
        /work/data/portrait8k /work/data/portrait16k

Links every image and annotation of ``--split`` of each ROOT into
``OUT/DAD-3DHeadsDataset/<split>/`` (symbolic links, nothing copied) and writes
the joined split file. Item ids must be unique across the roots (``dad3d synth``
ids carry the seed, so sets of different seeds join).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dad3dheads.data.format import (
    DATASET_DIR,
    atomic_write_json,
    read_split,
    resolve_root,
    split_file,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("roots", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--split", default="train")
    args = ap.parse_args()
    out_dir = args.out / DATASET_DIR
    entries, seen = [], set()
    for root in args.roots:
        ds = resolve_root(root)
        raw = json.loads(split_file(ds, args.split).read_text())
        ids = {r.item_id for r in read_split(ds, args.split)}
        clash = ids & seen
        if clash:
            raise SystemExit(f"{root}: item ids already taken, e.g. {sorted(clash)[:3]}")
        seen |= ids
        for rec in raw:
            for key in ("img_path", "annotation_path"):
                if rec.get(key):
                    dst = out_dir / rec[key]
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    if not dst.exists():
                        dst.symlink_to((ds / rec[key]).resolve())
            entries.append(rec)
    target = split_file(out_dir, args.split)
    if target.exists():
        raise SystemExit(f"{target} exists: choose another --out")
    atomic_write_json(target, entries)
    print(f"wrote {target} ({len(entries)} samples from {len(args.roots)} roots)")


if __name__ == "__main__":
    main()
