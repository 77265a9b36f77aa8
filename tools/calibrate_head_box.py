"""Measure the face box -> head box rule of ``dad3dheads.inference.detector``.

Runs RetinaFace on a synthetic split (``dad3d synth``), pairs each image's
most confident face with the ground-truth head box (the dataset's ``bbox``)
and prints the median ratios: head size / face size (x, y) and the head
centre's offset from the face centre in face-box units (x, y), with their
spread, plus the detection rate per pose class.

    python tools/calibrate_head_box.py --dataset data/synth --split test
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np
from PIL import Image

from dad3dheads.data.format import read_split, resolve_root
from dad3dheads.inference import RetinaFaceDetector


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--limit", type=int, default=500)
    args = ap.parse_args()
    root = resolve_root(args.dataset)
    records = read_split(root, args.split)[: args.limit]
    detector = RetinaFaceDetector(score_threshold=0.5)
    ratios, found, total = [], Counter(), Counter()
    for rec in records:
        pose = str((rec.attributes or {}).get("pose", "?"))
        total[pose] += 1
        image = np.asarray(Image.open(root / rec.img_path).convert("RGB"))
        dets = detector(image)
        if not dets:
            continue
        found[pose] += 1
        fx, fy, fw, fh = dets[0].bbox
        hx, hy, hw, hh = rec.bbox
        ratios.append(
            (
                hw / fw,
                hh / fh,
                ((hx + hw / 2) - (fx + fw / 2)) / fw,
                ((hy + hh / 2) - (fy + fh / 2)) / fh,
            )
        )
    r = np.array(ratios)
    print(f"{len(r)} of {len(records)} images with a face")
    for pose in sorted(total):
        print(f"  pose={pose}: {found[pose]}/{total[pose]} detected")
    names = ("scale_x", "scale_y", "shift_x", "shift_y")
    for k, name in enumerate(names):
        q1, med, q3 = np.percentile(r[:, k], [25, 50, 75])
        print(f"{name}: median {med:.3f} (quartiles {q1:.3f} .. {q3:.3f})")


if __name__ == "__main__":
    main()
