"""``dad3d predict-dataset``: a benchmark submission from a checkpoint and a dataset split."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from ..data.format import atomic_write_bytes, read_split, resolve_root
from ..data.torch_dataset import DAD3DHeadsDataset, crop_transform_from_tensor
from ..geometry.rotations import rotation_6d_to_matrix
from ..model import decode
from .module import DAD3DLightning

__all__ = ["load_checkpoint", "predict_dataset"]


def load_checkpoint(path: str | Path) -> DAD3DLightning:
    """A trained module from a checkpoint (its config and head model come with it)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: checkpoint not found")
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if "dad3d" not in ckpt:
        raise ValueError(f"{path}: not a dad3dheads checkpoint (no 'dad3d' entry)")
    module = DAD3DLightning(ckpt["dad3d"]["config"])
    module.load_state_dict(ckpt["state_dict"])
    return module.eval()


@torch.no_grad()
def predict_dataset(
    module: DAD3DLightning, root: str | Path, split: str, batch_size: int = 32
) -> dict[str, Any]:
    """``{item_id: {68_landmarks_2d, N_landmarks_3d, 7_landmarks_3d, rotation_matrix}}``.

    ``N_landmarks_3d`` are the posed vertices in image pixels (x right, y down)
    with depth in the same units (z away from the camera), the frame the
    benchmark's Z_n expects; Chamfer aligns them by the 7 keypoints.
    """
    dataset_dir = resolve_root(root)
    read_split(dataset_dir, split)  # fail early, with the file named
    ds = DAD3DHeadsDataset(
        dataset_dir, split, module.assets, image_size=module.cfg.model.image_size, train=False
    )
    loader = torch.utils.data.DataLoader(ds, batch_size=batch_size)
    out: dict[str, Any] = {}
    kp7 = [36, 39, 42, 45, 33, 48, 54]
    for batch in loader:
        res = module.net(batch["image"])
        _, crop, p = decode(res.params, module.spec, module.layer, module.cfg.model.image_size)
        R = rotation_6d_to_matrix(p.rotation)
        for b, item in enumerate(batch["item_id"]):
            T = crop_transform_from_tensor(batch["crop"][b])
            pts = T.invert(crop[b].double())
            lmk = module.landmarks68(pts[None].float())[0].double()
            out[item] = {
                "68_landmarks_2d": lmk[:, :2].numpy().round(3).tolist(),
                "N_landmarks_3d": pts.numpy().round(3).tolist(),
                "7_landmarks_3d": lmk[kp7].numpy().round(3).tolist(),
                "rotation_matrix": R[b].double().numpy().round(7).tolist(),
            }
    return out


def write_submission(sub: dict[str, Any], path: Path) -> None:
    if path.suffix == ".npz":
        from ..benchmark.io import save_submission_npz

        save_submission_npz(sub, path)
    else:
        import orjson

        atomic_write_bytes(path, orjson.dumps(sub, option=orjson.OPT_SERIALIZE_NUMPY))
