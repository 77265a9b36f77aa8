"""How a model's head-model coefficients sit in their valid ranges on real photos.

    python tools/coefficient_ranges.py --gt /work/data/real/val.json [--checkpoint synthetic]

Runs ``dad3d predict``'s pipeline (detection, its default test-time averaging)
on every image of a landmark dataset (``dad3d dataset import-landmarks``
output, or any ``--protocol`` that ``dad3d benchmark landmarks`` reads) and
prints, over the predicted heads: the largest expression weights (by unit,
with ``tongueOut`` always listed: a ribbon out of the mouth when high), the
largest shape coefficient against its bound, the jaw opening, the share of
coefficients at a bound, and the mesh's spread against the template's
radius (a vertex far outside the head shows there). The bounds are
``dad3dheads.headmodel.coefficient_bounds``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from dad3dheads.data.landmarks2d import load_landmark_dataset
from dad3dheads.headmodel import coefficient_bounds, load_head_model
from dad3dheads.inference import Predictor


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gt", type=Path, required=True)
    ap.add_argument("--protocol", default="generic")
    ap.add_argument("--checkpoint", help="a checkpoint or a shipped model's name")
    ap.add_argument("--limit", type=int)
    ap.add_argument("--batch", type=int, default=16)
    args = ap.parse_args()
    samples = load_landmark_dataset(args.protocol, args.gt)[: args.limit]
    pred = Predictor.load(args.checkpoint)
    layer = pred.model.layer
    data = load_head_model(pred.model.cfg.head_model)
    b = coefficient_bounds(data, layer.num_shape, layer.num_expression)
    names = list(data.metadata.get("expression_names") or [])[: layer.num_expression]
    template = torch.as_tensor(data.v_template)
    radius = float((template - template.mean(0)).norm(dim=1).max())
    shape, expr, jaw, spread = [], [], [], []
    for i in range(0, len(samples), args.batch):
        chunk = samples[i : i + args.batch]
        images = [np.asarray(Image.open(s.image).convert("RGB")) for s in chunk]
        for r in pred.predict_many(images):
            for h in r.heads:
                shape.append(np.asarray(h.params["shape"]))
                expr.append(np.asarray(h.params["expression"]))
                jaw.append(np.asarray(h.params["jaw"]))
                m = torch.as_tensor(h.mesh_vertices)
                spread.append(float((m - m.mean(0)).norm(dim=1).max()))
    S, E, J = np.stack(shape), np.stack(expr), np.stack(jaw)
    print(f"{len(S)} heads from {len(samples)} images; checkpoint {args.checkpoint or 'default'}")
    order = np.argsort(-E.max(0))
    shown = list(order[:8])
    if "tongueOut" in names and names.index("tongueOut") not in shown:
        shown.append(names.index("tongueOut"))
    print("expression unit        mean    p95     max")
    for k in shown:
        name = names[k] if k < len(names) else f"expr{k}"
        col = E[:, k]
        print(f"  {name:20s} {col.mean():6.3f} {np.percentile(col, 95):6.3f} {col.max():7.3f}")
    if "tongueOut" in names:
        # the open model's tongue tip passes its outer lip line at about 0.8 (jaw closed)
        out = int((E[:, names.index("tongueOut")] > 0.8).sum())
        print(f"tongueOut above 0.8 (the tip past the lips): {out} of {len(E)} heads")
    ratio = np.abs(S) / b.shape_high
    k = int(ratio.max(0).argmax())
    print(
        f"shape: largest |coefficient| {np.abs(S).max():.2f} SD (component {k}, "
        f"{ratio.max():.2f} of its bound); mean |coefficient| {np.abs(S).mean():.2f} SD"
    )
    print(
        f"jaw opening (rad): mean {J[:, 0].mean():.3f}, max {J[:, 0].max():.3f} "
        f"(bound {b.jaw_high[0]:.3f})"
    )
    low, high = b.as_vectors()
    packed = np.concatenate([S, E, J], axis=1)
    at = (np.isclose(packed, low, atol=1e-4) | np.isclose(packed, high, atol=1e-4)).mean()
    print(f"coefficients at a bound: {100 * at:.2f} %")
    sp = np.asarray(spread) / radius
    print(f"mesh spread / template radius: median {np.median(sp):.3f}, max {sp.max():.3f}")


if __name__ == "__main__":
    main()
