"""How low can a crop-based model's pose error go on a dataset? Two measurements.

    python tools/pose_floor.py --dataset /work/data/fresh --split test \
        [--oracle 120 [--submission sub.json]]

1. **Off-axis angle.** The benchmark's GT rotation is in the CAMERA frame (from
   the model-view matrix). A network that sees only the head crop sees the
   head relative to its viewing ray, which differs from the camera axis by
   the angle between the optical axis and the ray to the head centre. That
   angle's own pose error (``2 sqrt(2) sin(theta / 2)``) is printed: with
   off-centre heads and wide fields of view it is a floor no crop-only model
   can beat, whatever its training.
   Printed next: what remains once the ray is known (the viewing-ray
   correction of ``dad3dheads.geometry.view``, as ``model.rotation_frame:
   view`` applies it): the error of the ray through the head's anchor with
   the principal point assumed at the image centre, with the true focal
   length and with a fixed guess (``--focal-guess``, in image heights).
2. **Orthographic oracle** (``--oracle N``, first N samples): the best
   weak-perspective camera (rotation, scale, 2D shift) fitted to the GT
   projections of the exact GT mesh (L1 over the head vertices, started at the
   GT rotation, Adam). Its NME is what a perfect weak-perspective model would
   score; its pose error is how far the rotation that best explains the
   image is from the GT, first as it is, then taken as a view-frame rotation
   and composed with the ray. The same fit is then made with a perspective
   camera about the crop's centre ray (the true focal length in crop
   pixels, ``p = t + k x / (1 + k z / f)``): how much of the weak-perspective
   NME is the camera model's.
   ``--submission`` compares a submission's rotations with both the GT and
   the weak-perspective oracle's: a network pulled by its 2D losses towards
   the rotation that best explains the image under its weak-perspective
   camera would sit nearer the oracle than the GT.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from PIL import Image
from torch import Tensor

from dad3dheads.data.format import read_annotation, read_split, resolve_root
from dad3dheads.data.torch_dataset import DAD3DHeadsDataset
from dad3dheads.geometry.projection import MESH_OFFSET, project_to_image
from dad3dheads.geometry.rotations import rotation_6d_to_matrix, rotation_frobenius_error
from dad3dheads.geometry.view import intrinsics_from_projection, ray_rotation
from dad3dheads.headmodel import assets_from_model, load_head_model


def off_axis(root, split: str, num_vertices: int, focal_guess: float) -> None:
    angles, anchors, intr, sizes = [], [], [], []
    for rec in read_split(root, split):
        ann = read_annotation(root / rec.annotation_path, num_vertices)
        centre = ann.model_view[:3, :3] @ ann.vertices.mean(0) + ann.model_view[:3, 3]
        # the graphics camera looks down -z: angle between -z and the ray to the head
        cos = -centre[2] / np.linalg.norm(centre)
        angles.append(np.arccos(np.clip(cos, -1.0, 1.0)))
        with Image.open(root / rec.img_path) as im:
            W, H = im.size
        P, MV = torch.from_numpy(ann.projection), torch.from_numpy(ann.model_view)
        a, _ = project_to_image(-torch.tensor([MESH_OFFSET], dtype=P.dtype), MV, P, float(H))
        anchors.append(a[0])
        intr.append(intrinsics_from_projection(P, float(H)))
        sizes.append((W, H))
    a = np.array(angles)
    err = 2 * np.sqrt(2) * np.sin(a / 2)
    print(f"{len(a)} samples: off-axis angle mean {np.degrees(a).mean():.2f} deg, "
          f"max {np.degrees(a).max():.1f} deg; its pose error alone: mean {err.mean():.4f}, "
          f"median {np.median(err):.4f}")  # fmt: skip
    px, k = torch.stack(anchors), torch.stack(intr)
    wh = torch.tensor(sizes, dtype=k.dtype)
    exact = ray_rotation(px, k)
    for label, f in (
        ("the true focal length", k[:, :2]),
        (f"a fixed guess of {focal_guess} image heights", focal_guess * wh[:, 1:].expand(-1, 2)),
    ):
        guess = torch.cat((f, wh / 2), dim=1)
        e = rotation_frobenius_error(ray_rotation(px, guess), exact)
        print(f"viewing-ray correction, principal point at the image centre, {label}: "
              f"residual pose error mean {e.mean():.4f}, median {e.median():.4f}")  # fmt: skip


def oracle(items: list[dict], assets, perspective: bool = False) -> Tensor:
    """Fit the oracle on dataset ``items``, print its scores, return its camera-frame
    rotations (``R_ray @ R_fit``, ``(N, 3, 3)``)."""
    N = len(items)
    head = torch.as_tensor(assets.vertex_set("head"))
    X = torch.stack([it["vertices"][head] for it in items]).double()
    Y = torch.stack([it["vertices_crop"][head][:, :2] for it in items]).double()
    Rgt = torch.stack([it["rotation"] for it in items]).double()
    Xm = X.mean(1, keepdim=True)
    # focal length in crop pixels (perspective: a point at depth z, in model units,
    # in front of the centre is magnified by 1 / (1 + k z / f))
    f = torch.tensor(
        [float(it["intrinsics"][:2].mean() * it["crop"][2]) for it in items], dtype=X.dtype
    ).view(N, 1, 1)

    def project(points: Tensor, R: Tensor) -> Tensor:
        q = points @ R.transpose(-1, -2)
        d = 1.0 + q[..., 2:] * logs.exp() / f if perspective else 1.0
        return logs.exp() * q[..., :2] / d + t

    Xc = X - Xm
    p6 = Rgt[..., :2].transpose(-1, -2).reshape(N, 6).clone().requires_grad_(True)
    proj = (Xc @ Rgt.transpose(-1, -2))[..., :2]
    s0 = (Y - Y.mean(1, keepdim=True)).norm(dim=-1).mean(1) / proj.norm(dim=-1).mean(1)
    logs = s0.log().view(N, 1, 1).clone().requires_grad_(True)
    t = Y.mean(1, keepdim=True).clone().requires_grad_(True)
    opt = torch.optim.Adam([{"params": [p6, logs], "lr": 0.01}, {"params": [t], "lr": 0.5}])
    for step in range(2000):
        R = rotation_6d_to_matrix(p6)
        loss = (project(Xc, R) - Y).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step in (800, 1500):
            for g in opt.param_groups:
                g["lr"] *= 0.2
    with torch.no_grad():
        R = rotation_6d_to_matrix(p6)
        Xall = torch.stack([it["vertices"] for it in items]).double() - Xm
        Yall = torch.stack([it["vertices_crop"][:, :2] for it in items]).double()
        P = project(Xall, R)
        lp, lg = assets.landmarks68(P.float()), assets.landmarks68(Yall.float())
        norm = torch.tensor(
            [
                float(np.sqrt(float(it["bbox"][2] * it["bbox"][3]))) * float(it["crop"][2])
                for it in items
            ]
        )
        nme = (lp - lg).norm(dim=-1).mean(-1) / norm * 100
        pose = rotation_frobenius_error(R, Rgt)
        anchor = torch.stack([it["anchor"] for it in items])
        k = torch.stack([it["intrinsics"] for it in items])
        R_cam = ray_rotation(anchor, k).to(R.dtype) @ R
        pose_ray = rotation_frobenius_error(R_cam, Rgt)
    camera = "perspective" if perspective else "orthographic"
    print(
        f"{camera} oracle on {N} samples: NME {nme.mean():.3f}, pose error "
        f"{pose.mean():.4f} (median {pose.median():.4f}), head-vertex L1 {loss.item():.3f} px; "
        f"its rotation as a view-frame one (R_ray @ R_fit, true intrinsics): pose error "
        f"{pose_ray.mean():.4f} (median {pose_ray.median():.4f})"
    )
    return R_cam


def compare(items: list[dict], submission: str, R_oracle: Tensor) -> None:
    """A submission's rotations against the GT and the oracle's, on the oracle's ``items``."""
    from dad3dheads.benchmark.io import load_submission, validate_prediction

    ids = [it["item_id"] for it in items]
    preds = load_submission(submission)
    missing = [i for i in ids if i not in preds]
    if missing:
        raise SystemExit(f"{submission}: no prediction for {len(missing)} ids, e.g. {missing[0]}")
    Rp = torch.stack(
        [torch.as_tensor(validate_prediction(preds[i], i, submission).rotation) for i in ids]
    ).double()
    Rgt = torch.stack([it["rotation"] for it in items]).double()
    print(
        f"{submission}: pose error against the GT {rotation_frobenius_error(Rp, Rgt).mean():.4f}, "
        f"against the orthographic oracle's rotation "
        f"{rotation_frobenius_error(Rp, R_oracle.double()).mean():.4f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--oracle", type=int, default=0, help="also fit the oracle on N samples")
    ap.add_argument("--submission", help="with --oracle: compare its rotations with the oracle's")
    ap.add_argument("--focal-guess", type=float, default=1.5, help="in image heights")
    args = ap.parse_args()
    if args.submission and not args.oracle:
        ap.error("--submission needs --oracle N (it is compared on the oracle's samples)")
    assets = assets_from_model(load_head_model("open"))
    root = resolve_root(args.dataset)
    off_axis(root, args.split, assets.num_vertices, args.focal_guess)
    if args.oracle:
        ds = DAD3DHeadsDataset(root, args.split, assets, image_size=128)
        items = [ds[i] for i in range(min(args.oracle, len(ds)))]
        R_oracle = oracle(items, assets)
        oracle(items, assets, perspective=True)
        if args.submission:
            compare(items, args.submission, R_oracle)


if __name__ == "__main__":
    torch.manual_seed(0)
    main()
