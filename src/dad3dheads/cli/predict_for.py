"""``dad3d predict --for now|stirling|biwi ROOT --out PRED``: what each outside benchmark reads.

Runs ``dad3d predict``'s pipeline (its checkpoint, flip, zoom, shift and focal
options) on every image of a dataset copy and writes the predictions in the
layout the benchmark's own evaluator reads, so that ``dad3d benchmark
now|stirling|pose`` (or the official scripts) score them next:

* ``now``: every image of ``iphone_pictures/<subject>/<challenge>/``, cropped
  from the dataset's own face box (``detected_face/...npy``; the detector
  where there is none); ``PRED/<subject>/<challenge>/<image>.obj``, the
  NEUTRAL head (the predicted identity; expression, jaw and pose zero) in
  head-model space, millimetres, with ``<image>.npy``, its 7 NoW landmarks
  (``evaluations.landmarks``) from the model's 68-landmark embedding.
* ``stirling``: every image of ``Subset_2D_FG2018/HQ|LQ`` (the detector's
  largest face); ``PRED/<HQ|LQ>/<image>.obj`` and ``.npy`` as for NoW.
* ``biwi``: every frame of the native layout (the detector's largest face; the
  sequence's ``rgb.cal`` focal length unless ``--focal`` is given) or every
  crop of a pre-cropped ``.npz`` (its face box: the crops are face boxes grown
  by 0.4 of their size on each side, FSA-Net's margin); ``PRED/biwi_predictions.json``
  with each frame's vision-frame ``rotation_matrix`` and its BIWI
  ``pitch_yaw_roll_deg`` (``M = R F``), or the reason it has none.

An image without a face is reported and the others go on.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._args import check_output_folder

#: FSA-Net's crop margin: each side of the face box grown by this fraction of its size
NPZ_MARGIN = 0.4


@dataclass
class _Item:
    """One image to predict: its id, how to load it, its face box (or None: detect)."""

    id: str
    load: Callable[[], Any]
    box: tuple[float, float, float, float] | None = None
    focal: float | None = None


def _now_items(root: Path) -> Iterator[_Item]:
    from ..evaluations import NowLayout
    from ..headmodel.safe_pickle import load_npy_pickle
    from .predict_cmd import read_image

    layout = NowLayout.find(root)
    for im in layout.all_images():
        box = None
        path = layout.face_box(im)
        if path.is_file():
            d = load_npy_pickle(path)
            if isinstance(d, dict) and {"left", "right", "top", "bottom"} <= set(d):
                x0, x1, y0, y1 = (float(d[k]) for k in ("left", "right", "top", "bottom"))
                if x1 > x0 and y1 > y0:
                    box = (x0, y0, x1 - x0, y1 - y0)
        yield _Item(im.id, partial(read_image, layout.image(im)), box)


def _stirling_items(root: Path) -> Iterator[_Item]:
    from ..evaluations import StirlingLayout
    from .predict_cmd import read_image

    for im in StirlingLayout.find(root, need_scans=False).images():
        yield _Item(im.id, partial(read_image, im.path))


def _biwi_items(root: Path, focal: float | None) -> Iterator[_Item]:
    from ..evaluations import read_biwi
    from .predict_cmd import read_image

    ds = read_biwi(root)
    if ds.kind == "npz":
        images = ds.npz_images()
        for s in ds.samples:
            size = float(images.shape[2])
            side = size / (1.0 + 2.0 * NPZ_MARGIN)
            start = NPZ_MARGIN * side
            box = (start, start, side, side)
            yield _Item(s.id, partial(images.__getitem__, s.image), box, focal)
        return
    for s in ds.samples:
        cal = ds.calibration.get(s.sequence)
        f = focal if focal is not None else (cal.focal if cal else None)
        yield _Item(s.id, partial(read_image, Path(str(s.image))), None, f)


def _largest(heads: list[Any]) -> Any:
    return max(heads, key=lambda h: h.bbox[2] * h.bbox[3]) if heads else None


class _ShapeWriter:
    """Writes the neutral mesh (mm) and its 7 landmarks per image (NoW / Stirling)."""

    def __init__(self, predictor: Any, out: Path) -> None:
        import torch

        self.model, self.out, self.torch = predictor.model, out, torch
        self.faces = predictor.faces
        self.embedding = predictor.model.assets.landmarks_68

    def __call__(self, item: _Item, head: Any) -> None:
        import numpy as np

        from ..evaluations import landmarks_from_embedding
        from ..headmodel.export import save_obj

        buf = next(self.model.layer.buffers())
        shape = self.torch.tensor([head.params["shape"]], dtype=buf.dtype, device=buf.device)
        with self.torch.no_grad():
            v = self.model.layer(shape=shape).vertices[0].double().cpu().numpy() * 1000.0
        lm = landmarks_from_embedding(
            v, self.faces, self.embedding.face_index, self.embedding.barycentric
        )
        stem = self.out / item.id
        stem.parent.mkdir(parents=True, exist_ok=True)
        save_obj(stem.parent / f"{stem.name}.obj", v, self.faces)
        np.save(stem.parent / f"{stem.name}.npy", lm.astype(np.float64))

    def close(self, failed: dict[str, str], source: Path) -> None:
        return None


class _PoseWriter:
    """Collects each frame's rotation; writes ``biwi_predictions.json`` at the end."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.entries: dict[str, Any] = {}

    def __call__(self, item: _Item, head: Any) -> None:
        import numpy as np

        from ..evaluations import biwi_matrix_to_angles, rotation_to_biwi_matrix

        R = head.pose_rotation()  # the face frame's pose (headmodel/frame.py)
        angles = biwi_matrix_to_angles(rotation_to_biwi_matrix(R))
        self.entries[item.id] = {
            "rotation_matrix": np.round(R, 8).tolist(),
            "pitch_yaw_roll_deg": np.round(angles, 4).tolist(),
        }

    def close(self, failed: dict[str, str], source: Path) -> None:
        from ..io import atomic_write_json

        entries = dict(self.entries)
        entries.update({k: {"error": v} for k, v in failed.items()})
        atomic_write_json(
            self.out / "biwi_predictions.json",
            {
                "benchmark": "biwi",
                "source": str(source),
                "convention": "rotation_matrix: the vision-frame rotation R of the head's "
                "face frame (docs/conventions.md); pitch_yaw_roll_deg: BIWI's angles of M = R F",
                "predictions": dict(sorted(entries.items())),
            },
        )


def run_predict_for(args: argparse.Namespace) -> int:
    """``dad3d predict --for KIND ROOT --out PRED`` (module docstring)."""
    from tqdm import tqdm

    from ..inference import Predictor, RetinaFaceDetector
    from ..inference.detector import DETECT_MAX_PIXELS

    kind = args.benchmark_for
    if len(args.inputs) != 1:
        raise InputError(
            f"--for {kind} takes one input, the dataset's folder (or BIWI's .npz), got "
            f"{len(args.inputs)}"
        )
    if args.bbox:
        raise InputError(f"--for {kind} takes its boxes from the dataset or a detector, not --bbox")
    root = Path(args.inputs[0])
    check_output_folder(args.out)
    items = list(
        _now_items(root)
        if kind == "now"
        else _stirling_items(root)
        if kind == "stirling"
        else _biwi_items(root, args.focal)
    )
    predictor = Predictor.load(
        args.checkpoint,
        detector=RetinaFaceDetector(score_threshold=args.score_threshold),
        focal_length=args.focal,
        flip=args.flip,
        zooms=args.zoom,
        shift=args.shift,
        # the benchmarks' submissions as they were scored: the torch network, detection
        # at full size up to 2048 x 2048 (a dataset's faces may be small in its photos)
        backend="torch",
        torch_threads=None,
        detect_max_pixels=DETECT_MAX_PIXELS,
    )
    write = _PoseWriter(args.out) if kind == "biwi" else _ShapeWriter(predictor, args.out)
    failed: dict[str, str] = {}
    bar = tqdm(total=len(items), unit="img", disable=True if args.no_progress else None, desc=kind)
    for start in range(0, len(items), args.batch_size):
        chunk = items[start : start + args.batch_size]
        _predict_chunk(predictor, chunk, write, failed)
        bar.update(len(chunk))
    bar.close()
    write.close(failed, root)
    for key, why in list(failed.items())[:10]:
        print(f"{key}: {why}", file=sys.stderr)
    summary = {"out": str(args.out), "predicted": len(items) - len(failed), "failed": len(failed)}
    if args.json:
        print(json.dumps({**summary, "failures": failed}, indent=2))
    else:
        done = summary["predicted"]
        print(f"wrote {done} {kind} predictions to {args.out}; {len(failed)} failed")
    return 0


def _predict_chunk(
    predictor: Any, chunk: list[_Item], write: Callable[[_Item, Any], None], failed: dict[str, str]
) -> None:
    """Predict one batch of items (grouped by focal length) and write each one's result."""
    base = predictor.focal_length
    ready: list[tuple[_Item, Any]] = []
    for item in chunk:
        try:
            ready.append((item, item.load()))
        except ValueError as exc:  # an unreadable image: reported, the others go on
            failed[item.id] = str(exc)
    for focal in sorted({it.focal for it, _ in ready}, key=lambda f: (f is None, f or 0.0)):
        group = [(it, im) for it, im in ready if it.focal == focal]
        # the camera of these frames (BIWI's rgb.cal), read by the predictor at each run
        predictor.focal_length = focal if focal is not None else base
        results = predictor.predict_many(
            [im for _, im in group],
            [[it.box] if it.box else None for it, _ in group],
            [it.id for it, _ in group],
            box_kind="face",
        )
        for (item, _), res in zip(group, results, strict=True):
            head = _largest(res.heads)
            if head is None:
                failed[item.id] = "no face found"
            else:
                write(item, head)
    predictor.focal_length = base
