"""Where a view-frame model's pose error comes from: its focal estimate or its rotation.

    python tools/pose_error_parts.py --dataset /work/data/fresh --split test [--checkpoint CKPT]

Runs default inference (flip averaging) and prints the mean pose error three
ways: as scored (the viewing-ray correction with the network's focal length),
with each image's true focal length from its projection matrix instead (same
network rotation, same anchor), and the mean absolute error angle about each
camera axis (pitch about x, yaw about y, roll about z, from the rotation vector
of ``R_pred R_gt^T``) and its signed mean (a systematic bias). It also prints
how far the focal estimate is off (``|log(f_pred / f_true)|``). Reads the
split's annotations; without ``--checkpoint`` it uses the shipped default model.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from dad3dheads.data.format import read_annotation, read_split, resolve_root
from dad3dheads.data.torch_dataset import DAD3DHeadsDataset
from dad3dheads.geometry.projection import model_view_to_vision_rotation
from dad3dheads.geometry.rotations import rotation_frobenius_error
from dad3dheads.inference.default_model import default_checkpoint
from dad3dheads.train.predict import load_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--batch-size", type=int, default=32)
    args = ap.parse_args()

    module = load_checkpoint(args.checkpoint or default_checkpoint())
    if not module.view_frame:
        raise SystemExit(f"{args.checkpoint}: a camera-frame model has no focal estimate to test")
    root = resolve_root(args.dataset)
    annotation_paths = {r.item_id: r.annotation_path for r in read_split(root, args.split)}
    ds = DAD3DHeadsDataset(
        root,
        args.split,
        module.assets,
        image_size=module.cfg.model.image_size,
        train=False,
        targets=False,
    )
    scored, known_f, axes, log_f = [], [], [], []
    for batch in torch.utils.data.DataLoader(ds, batch_size=args.batch_size):
        with torch.no_grad():
            res = module.infer(batch["image"], batch["crop"], batch["image_size"], flip=True)
        for b, item in enumerate(batch["item_id"]):
            if annotation_paths[item] is None:
                raise SystemExit(f"{root}: {args.split}.json lists {item} without an annotation")
            ann = read_annotation(root / str(annotation_paths[item]))
            R_gt = model_view_to_vision_rotation(torch.from_numpy(ann.model_view).double())
            f_true = float(ann.projection[0, 0])
            one = slice(b, b + 1)
            R_known, _ = module.camera_rotation(
                res.rotation_net[one],
                res.translation[one],
                None,
                batch["crop"][one],
                batch["image_size"][one],
                focal=f_true,
            )
            R = res.rotation[b].double()
            scored.append(float(rotation_frobenius_error(R, R_gt)))
            known_f.append(float(rotation_frobenius_error(R_known[0].double(), R_gt)))
            axes.append(Rotation.from_matrix((R @ R_gt.T).numpy()).as_rotvec())
            log_f.append(abs(np.log(float(res.focal[b]) / f_true)))
    deg = np.degrees(np.mean(np.abs(axes), axis=0))
    bias = np.degrees(np.mean(axes, axis=0))
    print(
        f"{len(scored)} samples: pose error as scored {np.mean(scored):.4f}; "
        f"with the true focal length {np.mean(known_f):.4f}"
    )
    print(
        f"focal estimate |log(f_pred / f_true)|: mean {np.mean(log_f):.3f}, "
        f"median {np.median(log_f):.3f}"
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
