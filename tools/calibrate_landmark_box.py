"""Measure the landmark box -> detector face box rule (``dad3dheads.data.boxes``).

Reads a JSON written by ``dad3d dataset import-landmarks`` (the detector's box
of every annotated face beside its 68 landmarks) and prints the medians and
quartiles of the face box's size and centre offset relative to the 68-point
box: ``LANDMARK_FACE_SCALE`` and ``LANDMARK_FACE_SHIFT`` are these medians
(x shift set to 0 by left / right symmetry). ``$REAL_FACES`` is the folder of
the real photos (``docs/results.md``):

    dad3d dataset import-landmarks --gt $REAL_FACES/train/annotations.json \\
        --out /work/data/real/train.json
    python tools/calibrate_landmark_box.py /work/data/real/train.json
"""

from __future__ import annotations

import argparse

import numpy as np

from dad3dheads.data.boxes import landmark_box
from dad3dheads.data.landmarks2d import read_landmark_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("faces", help="JSON from dad3d dataset import-landmarks")
    args = ap.parse_args()
    rows = []
    for s in read_landmark_json(args.faces):
        if s.box_source != "detector" or s.face_box is None:
            continue
        lx, ly, lw, lh = landmark_box(s.landmarks)
        fx, fy, fw, fh = s.face_box
        rows.append(
            (
                fw / lw,
                fh / lh,
                (fx + fw / 2 - lx - lw / 2) / lw,
                (fy + fh / 2 - ly - lh / 2) / lh,
            )
        )
    a = np.array(rows)
    print(f"{len(a)} detected faces")
    for i, name in enumerate(("scale_x", "scale_y", "shift_x", "shift_y")):
        q1, med, q3 = np.percentile(a[:, i], [25, 50, 75])
        print(f"{name}: median {med:.3f} (quartiles {q1:.3f} .. {q3:.3f})")


if __name__ == "__main__":
    main()
