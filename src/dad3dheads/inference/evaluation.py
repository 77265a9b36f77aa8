"""Predictions for the outside benchmarks (NoW, Stirling/ESRC, BIWI), in the layout each
one's evaluator reads (``dad3d predict --for now|stirling|biwi ROOT --out PRED``).

>>> from dad3dheads.inference import Predictor
>>> from dad3dheads.inference.evaluation import EVALUATION_SETTINGS, predict_for_benchmark
>>> predictor = Predictor.load(**EVALUATION_SETTINGS)
>>> run = predict_for_benchmark(predictor, "now", Path("NoW_Dataset"), Path("pred"))
>>> run.predicted, run.failed        # how many written; image id -> why not

The predictor's settings apply (checkpoint, flip, zoom, shift, focal length) on every
image of a dataset copy, and ``dad3d benchmark now|stirling|pose`` (or the official
scripts) score what is written:

* ``now``: every image of ``iphone_pictures/<subject>/<challenge>/``
  (:class:`~dad3dheads.evaluations.NowLayout`: ROOT is ``NoW_Dataset``, its
  ``final_release_version`` or a folder holding ``NoW_Dataset``), cropped from the
  dataset's own face box (``detected_face/...npy``; the detector where there is none);
  ``PRED/<subject>/<challenge>/<image>.obj``, the NEUTRAL head (the predicted identity;
  expression, jaw and pose zero) in head-model space, millimetres, with ``<image>.npy``,
  its 7 NoW landmarks ``(7, 3)`` (:mod:`dad3dheads.evaluations.landmarks`) from the
  model's 68-landmark embedding.
* ``stirling``: every image of ``Subset_2D_FG2018/HQ|LQ`` (the detector's largest face);
  ``PRED/<HQ|LQ>/<image>.obj`` and ``.npy`` as for NoW.
* ``biwi``: every frame of the native layout (the detector's largest face; the
  sequence's ``rgb.cal`` focal length unless the predictor has one) or every crop of a
  pre-cropped ``.npz`` (its face box: the crops are face boxes grown by 0.4 of their
  size on each side, FSA-Net's margin); ``PRED/biwi_predictions.json`` with each frame's
  vision-frame ``rotation_matrix`` and its BIWI ``pitch_yaw_roll_deg`` (``M = R F``), or
  the reason it has none.

An image without a face, or one that cannot be read, is listed in the result's
``failed`` and the others go on; a dataset folder that is not the layout raises an
:class:`~dad3dheads.errors.InputError`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..errors import InputError
from .batch import read_image
from .detector import DETECT_MAX_PIXELS

if TYPE_CHECKING:
    from .predictor import HeadPrediction, Predictor

__all__ = [
    "BENCHMARKS",
    "EVALUATION_SETTINGS",
    "NPZ_MARGIN",
    "BenchmarkItem",
    "BenchmarkRun",
    "benchmark_items",
    "predict_for_benchmark",
]

#: the benchmarks ``predict_for_benchmark`` writes for
BENCHMARKS = ("now", "stirling", "biwi")
#: FSA-Net's crop margin: each side of the face box grown by this fraction of its size
NPZ_MARGIN = 0.4
#: the :class:`~dad3dheads.inference.predictor.Predictor` settings the benchmarks'
#: submissions were made with: the torch network on the CPU, detection at full size up
#: to 2048 x 2048 (a dataset's faces may be small in its photos)
EVALUATION_SETTINGS: dict[str, Any] = {
    "backend": "torch",
    "device": "cpu",
    "detect_max_pixels": DETECT_MAX_PIXELS,
}


@dataclass
class BenchmarkItem:
    """One image to predict: its id, how to load it, its face box ``[x, y, w, h]`` (or
    ``None``: detect), and its camera's focal length in pixels when the dataset has it."""

    id: str
    load: Callable[[], np.ndarray]
    box: tuple[float, float, float, float] | None = None
    focal: float | None = None


@dataclass
class BenchmarkRun:
    """What :func:`predict_for_benchmark` did: the images predicted, and per image id
    the reason another one was not (unreadable, no face found)."""

    kind: str
    out: Path
    total: int
    failed: dict[str, str] = field(default_factory=dict)

    @property
    def predicted(self) -> int:
        return self.total - len(self.failed)


def _now_items(root: Path) -> Iterator[BenchmarkItem]:
    from ..evaluations import NowLayout
    from ..headmodel.safe_pickle import load_npy_pickle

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
        yield BenchmarkItem(im.id, partial(read_image, layout.image(im)), box)


def _stirling_items(root: Path) -> Iterator[BenchmarkItem]:
    from ..evaluations import StirlingLayout

    for im in StirlingLayout.find(root, need_scans=False).images():
        yield BenchmarkItem(im.id, partial(read_image, im.path))


def _biwi_items(root: Path, focal: float | None) -> Iterator[BenchmarkItem]:
    from ..evaluations import read_biwi

    ds = read_biwi(root)
    if ds.kind == "npz":
        images = ds.npz_images()
        for s in ds.samples:
            size = float(images.shape[2])
            side = size / (1.0 + 2.0 * NPZ_MARGIN)
            start = NPZ_MARGIN * side
            box = (start, start, side, side)
            yield BenchmarkItem(s.id, partial(images.__getitem__, s.image), box, focal)
        return
    for s in ds.samples:
        cal = ds.calibration.get(s.sequence)
        f = focal if focal is not None else (cal.focal if cal else None)
        yield BenchmarkItem(s.id, partial(read_image, Path(str(s.image))), None, f)


def benchmark_items(kind: str, root: Path, focal: float | None = None) -> list[BenchmarkItem]:
    """The images of the ``kind`` dataset's copy at ``root`` (module docstring); ``focal``:
    BIWI's camera for every frame instead of each sequence's ``rgb.cal``."""
    if kind == "now":
        return list(_now_items(root))
    if kind == "stirling":
        return list(_stirling_items(root))
    if kind == "biwi":
        return list(_biwi_items(root, focal))
    raise InputError(f"no benchmark {kind!r}; predictions are written for {', '.join(BENCHMARKS)}")


def _largest(heads: list[HeadPrediction]) -> HeadPrediction | None:
    return max(heads, key=lambda h: h.bbox[2] * h.bbox[3]) if heads else None


class _Writer(Protocol):
    def __call__(self, item: BenchmarkItem, head: HeadPrediction) -> None: ...

    def close(self, failed: dict[str, str], source: Path) -> None: ...


class _ShapeWriter:
    """Writes the neutral mesh (mm) and its 7 landmarks per image (NoW / Stirling)."""

    def __init__(self, predictor: Predictor, out: Path) -> None:
        self.model, self.out = predictor.model, out
        self.faces = predictor.faces
        self.embedding = predictor.model.assets.landmarks_68

    def __call__(self, item: BenchmarkItem, head: HeadPrediction) -> None:
        import torch

        from ..evaluations import landmarks_from_embedding
        from ..headmodel.export import save_obj

        buf = next(self.model.layer.buffers())
        shape = torch.tensor([head.params["shape"]], dtype=buf.dtype, device=buf.device)
        with torch.no_grad():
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

    def __call__(self, item: BenchmarkItem, head: HeadPrediction) -> None:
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


def predict_for_benchmark(
    predictor: Predictor,
    kind: str,
    root: Path,
    out: Path,
    batch_size: int = 8,
    progress: bool = False,
) -> BenchmarkRun:
    """Predict every image of the ``kind`` dataset at ``root`` (:data:`BENCHMARKS`) and
    write what its evaluator reads under ``out`` (module docstring); ``batch_size``
    images per network batch, a progress bar on stderr with ``progress``."""
    from tqdm import tqdm

    if batch_size < 1:
        raise InputError(f"batch_size must be at least 1, got {batch_size}")
    items = benchmark_items(kind, root, predictor.focal_length)
    write: _Writer = _PoseWriter(out) if kind == "biwi" else _ShapeWriter(predictor, out)
    run = BenchmarkRun(kind, out, len(items))
    bar = tqdm(total=len(items), unit="img", disable=None if progress else True, desc=kind)
    for start in range(0, len(items), batch_size):
        chunk = items[start : start + batch_size]
        _predict_chunk(predictor, chunk, write, run.failed)
        bar.update(len(chunk))
    bar.close()
    write.close(run.failed, root)
    return run


def _predict_chunk(
    predictor: Predictor, chunk: list[BenchmarkItem], write: _Writer, failed: dict[str, str]
) -> None:
    """Predict one batch of items (grouped by focal length) and write each one's result."""
    ready: list[tuple[BenchmarkItem, np.ndarray]] = []
    for item in chunk:
        try:
            ready.append((item, item.load()))
        except ValueError as exc:  # an unreadable image: reported, the others go on
            failed[item.id] = str(exc)
    for focal in sorted({it.focal for it, _ in ready}, key=lambda f: (f is None, f or 0.0)):
        group = [(it, im) for it, im in ready if it.focal == focal]
        # the camera of these frames (BIWI's rgb.cal), for this call only
        results = predictor.predict_many(
            [im for _, im in group],
            [[it.box] if it.box else None for it, _ in group],
            [it.id for it, _ in group],
            box_kind="face",
            focal_length=focal,
        )
        for (item, _), res in zip(group, results, strict=True):
            head = _largest(res.heads)
            if head is None:
                failed[item.id] = "no face found"
            else:
                write(item, head)
