"""Where a view-frame model's pose error comes from: its anchor, its focal estimate or
its rotation.

    python tools/pose_error_parts.py --dataset /work/data/fresh --split test \
        [--checkpoint CKPT] [--shift PX]

Runs default inference (flip averaging, the test-time shifts of ``--shift``,
default the CLI's) and prints the mean pose error as scored (the viewing-ray
correction through the predicted anchor, with the network's focal length),
then with each image's true anchor (the projection of the rotation centre),
true focal length (from its projection matrix), or both, in place of the
prediction: the same network rotation each time, so what each substitution
gains is what that estimate costs. The error with both true is the
network's own view-frame rotation error. It also prints how far the anchor
is off (crop pixels) and the focal estimate (``|log(f_pred / f_true)|``),
and the mean absolute error angle about each camera axis (pitch about x,
yaw about y, roll about z, from the rotation vector of ``R_pred R_gt^T``)
with its signed mean (a systematic bias). Reads the split's annotations;
without ``--checkpoint`` it uses the shipped default model.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from dad3dheads.data.format import resolve_root
from dad3dheads.data.torch_dataset import DAD3DHeadsDataset
from dad3dheads.defaults import DEFAULT_SHIFT
from dad3dheads.geometry.rotations import rotation_frobenius_error
from dad3dheads.geometry.view import to_camera_frame
from dad3dheads.inference.default_model import default_checkpoint
from dad3dheads.inference.tta import diagonal_shifts, infer
from dad3dheads.model.checkpoint import load_model as load_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--shift", type=float, default=DEFAULT_SHIFT)
    ap.add_argument("--batch-size", type=int, default=32)
    args = ap.parse_args()

    module = load_checkpoint(args.checkpoint or default_checkpoint())
    if not module.view_frame:
        raise SystemExit(f"{args.checkpoint}: a camera-frame model has no focal estimate to test")
    S = module.image_size
    ds = DAD3DHeadsDataset(
        resolve_root(args.dataset), args.split, module.assets, image_size=S, train=False
    )
    keys = ("scored", "true anchor", "true focal", "both true")
    err: dict[str, list[torch.Tensor]] = {k: [] for k in keys}
    axes, log_f, anchor_px = [], [], []
    for batch in torch.utils.data.DataLoader(ds, batch_size=args.batch_size):
        with torch.no_grad():
            res = infer(
                module,
                batch["image"],
                batch["crop"],
                batch["image_size"],
                flip=True,
                shifts=diagonal_shifts(args.shift),
            )
        crop = batch["crop"].double()
        R_gt, K_true = batch["rotation"].double(), batch["intrinsics"].double()
        centre = batch["image_size"].double() / 2
        f = res.focal.double()
        K_pred = torch.stack((f, f, centre[:, 0], centre[:, 1]), dim=-1)
        K_known = torch.stack((K_true[:, 0], K_true[:, 0], centre[:, 0], centre[:, 1]), dim=-1)
        anchor = module.anchor_to_image(res.anchor, crop)
        true_anchor = batch["anchor"].double()
        Rv = res.rotation_net.double()
        for key, a, K in (
            ("scored", anchor, K_pred),
            ("true anchor", true_anchor, K_pred),
            ("true focal", anchor, K_known),
            ("both true", true_anchor, K_known),
        ):
            err[key].append(rotation_frobenius_error(to_camera_frame(Rv, a, K), R_gt))
        anchor_px.append(((anchor - true_anchor) * crop[:, 2:3]).norm(dim=-1))
        log_f.append((torch.log(f) - torch.log(K_true[:, 0])).abs())
        rel = res.rotation.double() @ R_gt.transpose(-1, -2)
        axes.append(Rotation.from_matrix(rel.numpy()).as_rotvec())
    mean = {k: float(torch.cat(v).mean()) for k, v in err.items()}
    a_px, lf = torch.cat(anchor_px), torch.cat(log_f)
    deg = np.degrees(np.mean(np.abs(np.concatenate(axes)), axis=0))
    bias = np.degrees(np.mean(np.concatenate(axes), axis=0))
    print(
        f"{len(a_px)} samples (shift {args.shift:g}): pose error as scored {mean['scored']:.4f}; "
        f"with the true anchor {mean['true anchor']:.4f}; with the true focal length "
        f"{mean['true focal']:.4f}; with both {mean['both true']:.4f}"
    )
    print(
        f"anchor error: mean {float(a_px.mean()):.2f} crop px, median {float(a_px.median()):.2f}; "
        f"focal estimate |log(f_pred / f_true)|: mean {float(lf.mean()):.3f}, "
        f"median {float(lf.median()):.3f}"
    )
    print(
        f"mean |error angle| about x (pitch) {deg[0]:.2f} deg, y (yaw) {deg[1]:.2f}, "
        f"z (roll) {deg[2]:.2f}"
    )
    print(
        f"mean signed error angle (a bias) about x {bias[0]:+.2f} deg, y {bias[1]:+.2f}, "
        f"z {bias[2]:+.2f}"
    )


if __name__ == "__main__":
    main()
