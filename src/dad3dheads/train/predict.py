"""``dad3d predict-dataset``: a benchmark submission from a checkpoint and a dataset split."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from ..data.format import atomic_write_bytes, read_split, resolve_root
from ..data.torch_dataset import DAD3DHeadsDataset, crop_transform_from_tensor
from ..errors import InputError
from .ema import EMA_KEY
from .module import DEFAULT_SHIFT, DAD3DLightning, diagonal_shifts

__all__ = ["export_model", "load_checkpoint", "predict_dataset", "write_submission"]


def _net_state(ckpt: dict[str, Any], ema: bool | None) -> dict[str, Any]:
    """The network's weights of a checkpoint: its EMA (``optim.ema_decay``) when it has one
    and ``ema`` is not ``False``, else the trained weights."""
    meta = ckpt["dad3d"]
    averaged = meta.get(EMA_KEY)
    if ema and averaged is None and meta.get("weights") != "ema":  # a slim export holds one set
        raise InputError("the checkpoint has no EMA weights (optim.ema_decay was 0)")
    state = {k[4:]: v for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
    if averaged is not None and ema is not False:
        # the EMA holds the floating-point tensors; BatchNorm's step counters come from the rest
        state.update(averaged)
    return state


def _load_tensors_only(path: Path) -> Any:
    """A checkpoint read with ``weights_only=True``: tensors, containers and
    primitives only, so a file cannot run code when it is opened (a pickle that
    names any other callable is refused, with the file in the message)."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise InputError(
            f"{path}: not a readable dad3dheads checkpoint (loaded as tensors and plain "
            f"data only; anything else is refused so that no file runs code): {exc}"
        ) from exc


def load_checkpoint(path: str | Path, ema: bool | None = None) -> DAD3DLightning:
    """A trained module from a checkpoint (its config and head model come with it).

    ``ema``: ``None`` loads the moving average of the weights when the run kept
    one (``optim.ema_decay``, :mod:`dad3dheads.train.ema`), ``False`` the
    trained weights, ``True`` the average or an error.

    Accepts a full ``dad3d train`` checkpoint or a slim one from
    :func:`export_model`. The head model named in the checkpoint is loaded
    again and must have the same content hash as at training time.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    ckpt = _load_tensors_only(path)
    if not isinstance(ckpt, dict) or "dad3d" not in ckpt:
        raise InputError(f"{path}: not a dad3dheads checkpoint (no 'dad3d' entry)")
    meta = ckpt["dad3d"]
    module = DAD3DLightning(meta["config"], init_pretrained=False)
    want = meta.get("head_model_sha256") or ""
    if want and module.head_model_hash and want != module.head_model_hash:
        raise InputError(
            f"{path}: trained with head model {meta.get('head_model')!r} of content hash "
            f"{want[:12]}..., but {module.cfg.model.head_model!r} now loads "
            f"{module.head_model_hash[:12]}..."
        )
    state = _net_state(ckpt, ema)
    try:
        module.net.load_state_dict(state)
    except RuntimeError as exc:
        raise InputError(f"{path}: the weights do not fit the config's network ({exc})") from exc
    module.checkpoint_label = str(meta.get("label", ""))
    return module.eval()


def export_model(checkpoint: str | Path, out: str | Path, label: str) -> Path:
    """A slim copy of a checkpoint: network weights, config, head-model identity, ``label``.

    Drops the optimiser state and the head-model layer's buffers (rebuilt from
    the head model at load time). The weights are the run's moving average when
    it kept one (``dad3d.weights`` says which).
    """
    ckpt = _load_tensors_only(Path(checkpoint))
    if not isinstance(ckpt, dict) or "dad3d" not in ckpt:
        raise InputError(f"{checkpoint}: not a dad3dheads checkpoint (no 'dad3d' entry)")
    meta = {k: v for k, v in ckpt["dad3d"].items() if k != EMA_KEY}
    meta["weights"] = "ema" if EMA_KEY in ckpt["dad3d"] else meta.get("weights", "trained")
    slim = {
        "dad3d": {**meta, "label": label, "epoch": ckpt.get("epoch")},
        "state_dict": {f"net.{k}": v for k, v in _net_state(ckpt, None).items()},
    }
    out = Path(out)
    tmp = out.with_suffix(".tmp")
    torch.save(slim, tmp)
    tmp.replace(out)
    return out


@torch.no_grad()
def predict_dataset(
    module: DAD3DLightning,
    root: str | Path,
    split: str,
    batch_size: int = 32,
    focal: float | None = None,
    flip: bool = True,
    landmarks: str = "fused",
    zooms: tuple[float, ...] = (1.0,),
    shift: float = DEFAULT_SHIFT,
    progress: bool = False,
) -> dict[str, Any]:
    """``{item_id: {68_landmarks_2d, N_landmarks_3d, 7_landmarks_3d, rotation_matrix}}``.

    ``N_landmarks_3d`` are the posed vertices in image pixels (x right, y down)
    with depth in the same units (z away from the camera), the frame the
    benchmark's Z_n expects; Chamfer aligns them by the 7 keypoints.
    ``rotation_matrix`` is camera-frame (:meth:`DAD3DLightning.camera_rotation`):
    ``focal`` (image pixels) is the camera's focal length when known, else a
    view-frame model estimates it. Only the images and boxes are read
    (``targets=False``): no annotation file is opened. ``flip``: average
    with the mirrored crop; ``zooms``, ``shift``: more test-time views
    (:meth:`DAD3DLightning.infer`); ``landmarks``: the source of ``68_landmarks_2d``
    (:meth:`DAD3DLightning.infer`; the 3D points always come from the mesh).
    ``progress``: a progress bar on stderr.

    An unreadable image (missing, truncated, corrupt, too large) is fatal: a
    benchmark submission must hold every sample of the split, so the first such
    image raises a ``ValueError`` naming the split, the sample's ``item_id`` and
    the file (:class:`~dad3dheads.data.torch_dataset.DAD3DHeadsDataset`), and
    nothing is returned to write: ``dad3d predict-dataset`` prints that one line
    and writes no submission, partial or otherwise.
    """
    dataset_dir = resolve_root(root)
    read_split(dataset_dir, split)  # fail early, with the file named
    module.warn_if_focal_unused(focal)
    ds = DAD3DHeadsDataset(
        dataset_dir,
        split,
        module.assets,
        image_size=module.cfg.model.image_size,
        train=False,
        targets=False,
    )
    loader = torch.utils.data.DataLoader(ds, batch_size=batch_size)
    out: dict[str, Any] = {}
    kp7 = [36, 39, 42, 45, 33, 48, 54]
    from tqdm import tqdm

    # off with progress=False, and when stderr is not a terminal (no \r lines in logs)
    bar = tqdm(total=len(ds), desc="predict", unit="img", disable=None if progress else True)
    for batch in loader:
        bar.update(len(batch["item_id"]))
        res = module.infer(
            batch["image"],
            batch["crop"],
            batch["image_size"],
            focal=focal,
            flip=flip,
            landmarks=landmarks,
            zooms=zooms,
            shifts=diagonal_shifts(shift),
        )
        for b, item in enumerate(batch["item_id"]):
            T = crop_transform_from_tensor(batch["crop"][b])
            pts, lmk = module.crop_to_image(res.crop_points[b], T)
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
    if path.suffix == ".npz":
        from ..benchmark.io import save_submission_npz

        save_submission_npz(sub, path)
    else:
        import orjson

        atomic_write_bytes(path, orjson.dumps(sub, option=orjson.OPT_SERIALIZE_NUMPY))
