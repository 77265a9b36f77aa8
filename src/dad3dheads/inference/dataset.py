"""``dad3d predict-dataset``: a benchmark submission from a model and a dataset split."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from ..data.format import read_split, resolve_root
from ..data.torch_dataset import DAD3DHeadsDataset
from ..defaults import DEFAULT_SHIFT
from ..geometry.crop import CropBatch
from ..headmodel.assets import ALIGNMENT_KEYPOINTS_68
from ..io import atomic_write_bytes
from ..model.regressor import HeadRegressor, Pass
from .tta import diagonal_shifts, infer

__all__ = ["predict_dataset", "write_submission"]


@torch.no_grad()
def predict_dataset(
    model: HeadRegressor,
    root: str | Path,
    split: str,
    batch_size: int = 32,
    focal: float | None = None,
    flip: bool = True,
    landmarks: str = "fused",
    zooms: tuple[float, ...] = (1.0,),
    shift: float = DEFAULT_SHIFT,
    progress: bool = False,
    network: Callable[[Sequence[Tensor]], list[Pass]] | None = None,
    indices: Sequence[int] | None = None,
) -> dict[str, Any]:
    """``{item_id: {68_landmarks_2d, N_landmarks_3d, 7_landmarks_3d, rotation_matrix}}``.

    ``N_landmarks_3d`` are the posed vertices in image pixels (x right, y down)
    with depth in the same units (z away from the camera), the frame the
    benchmark's Z_n expects; Chamfer aligns them by the 7 keypoints.
    ``rotation_matrix`` is camera-frame (:meth:`HeadRegressor.camera_rotation`):
    ``focal`` (image pixels) is the camera's focal length when known, else a
    view-frame model estimates it. Only the images and boxes are read
    (``targets=False``): no annotation file is opened. ``flip``: average with
    the mirrored crop; ``zooms``, ``shift``: more test-time views; ``landmarks``:
    the source of ``68_landmarks_2d`` (:func:`~dad3dheads.inference.tta.infer`;
    the 3D points always come from the mesh). ``progress``: a progress bar on
    stderr (only when it is a terminal). ``network``: what runs the crops of the
    test-time views (default: ``model`` in torch; an
    :class:`~dad3dheads.inference.onnx_backend.OnnxNetwork` of it for onnxruntime).
    ``indices``: only these samples of the split (positions in its file, in order), in
    batches of ``batch_size`` as given (a part of a Ray run, :mod:`dad3dheads.scale`).

    An unreadable image (missing, truncated, corrupt, too large) is fatal: a
    benchmark submission must hold every sample of the split, so the first such
    image raises an ``InputError`` naming the split, the sample's ``item_id`` and
    the file (:class:`~dad3dheads.data.torch_dataset.DAD3DHeadsDataset`), and
    nothing is returned to write: ``dad3d predict-dataset`` prints that one line
    and writes no submission, partial or otherwise.
    """
    from tqdm import tqdm

    dataset_dir = resolve_root(root)
    read_split(dataset_dir, split)  # fail early, with the file named
    model.warn_if_focal_unused(focal)
    ds = DAD3DHeadsDataset(
        dataset_dir, split, model.assets, image_size=model.image_size, train=False, targets=False
    )
    part = ds if indices is None else torch.utils.data.Subset(ds, list(indices))
    loader = torch.utils.data.DataLoader(part, batch_size=batch_size)
    out: dict[str, Any] = {}
    kp7 = list(ALIGNMENT_KEYPOINTS_68)
    bar = tqdm(total=len(part), desc="predict", unit="img", disable=None if progress else True)
    for batch in loader:
        bar.update(len(batch["item_id"]))
        crops = CropBatch.from_packed(batch["crop"])
        res = infer(
            model,
            batch["image"],
            crops,
            batch["image_size"],
            focal=focal,
            flip=flip,
            landmarks=landmarks,
            zooms=zooms,
            shifts=diagonal_shifts(shift),
            network=network,
        )
        for b, item in enumerate(batch["item_id"]):
            T = crops[b]
            pts, lmk = model.crop_to_image(res.crop_points[b], T)
            lmk2d = T.invert(res.landmarks[b].double())
            out[item] = {
                "68_landmarks_2d": lmk2d.numpy().round(3).tolist(),
                "N_landmarks_3d": pts.numpy().round(3).tolist(),
                "7_landmarks_3d": lmk[kp7].numpy().round(3).tolist(),
                "rotation_matrix": res.rotation[b].double().numpy().round(7).tolist(),
            }
    bar.close()
    return out


def write_submission(sub: dict[str, Any], path: Path) -> None:
    """``sub`` as the benchmark's JSON (or its compact ``.npz`` form), written atomically."""
    if path.suffix == ".npz":
        from ..benchmark.io import save_submission_npz

        save_submission_npz(sub, path)
    else:
        import orjson

        atomic_write_bytes(path, orjson.dumps(sub, option=orjson.OPT_SERIALIZE_NUMPY))
