"""Photos on disk (the files and folders given: :func:`dad3dheads.io.collect_images`): their
output names, and their predictions written (what ``dad3d predict`` does with its image inputs).

>>> from dad3dheads import Predictor
>>> from dad3dheads.io import collect_images
>>> from dad3dheads.inference.batch import output_names, predict_files
>>> files = collect_images([Path("photos/")])
>>> for r in predict_files(Predictor.load(), files, Path("preds"), output_names(files)):
...     print(r.path, r.error or f"{len(r.prediction.heads)} heads")

Each image gets ``OUT/NAME.json``, ``OUT/NAME_<k>.obj`` (one mesh per head) and
``OUT/NAME_overlay.png`` (:func:`~dad3dheads.inference.outputs.write_prediction`). An image
that cannot be read (or a given box that does not lie on it) is a result with its
``error``, and the others go on; the functions raise :class:`~dad3dheads.errors.InputError`
only for what stops the whole run (a missing input, an empty folder).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..io import shown_path

if TYPE_CHECKING:
    from .predictor import ImagePrediction, Predictor

__all__ = [
    "BOX_RANGE",
    "FileResult",
    "check_boxes_in_image",
    "output_names",
    "predict_files",
    "read_image",
]

#: how far a given box may reach beyond its image, in image sizes
BOX_RANGE = 2.0


def read_image(path: Path) -> np.ndarray:
    """The photo as displayed (EXIF orientation applied, 16-bit converted by range); a
    ``ValueError`` naming the file when it is not a readable image."""
    from ..data.images import load_rgb

    return load_rgb(path)


def check_boxes_in_image(
    boxes: Sequence[tuple[float, float, float, float]], width: int, height: int, path: Path
) -> None:
    """Each box ``[x, y, w, h]`` must overlap the image and stay within :data:`BOX_RANGE`
    image sizes of it (a box a million pixels wide is a typo, and would be drawn as one);
    an ``InputError`` naming ``path`` otherwise."""
    S = float(max(width, height))
    for x, y, w, h in boxes:
        overlaps = x < width and y < height and x + w > 0 and y + h > 0
        near = min(x, y) >= -BOX_RANGE * S and max(x + w, y + h) <= (BOX_RANGE + 1) * S
        if not (overlaps and near):
            raise InputError(
                f"{path}: --bbox {x:g},{y:g},{w:g},{h:g} does not lie on the {width}x{height} "
                f"image (it must overlap it and reach at most {BOX_RANGE:g} image sizes beyond)"
            )


def output_names(files: Sequence[Path]) -> list[str]:
    """Each input's output name, unique within the run (ignoring case): its stem when no
    other input has that stem, else its file name with the extension, else (same file name
    in several folders) its path under the inputs' common folder with ``/`` as ``__``; a
    name still taken by an earlier input gets ``-2``, ``-3``, ..."""
    stems = Counter(f.stem.lower() for f in files)
    names = [f.stem if stems[f.stem.lower()] == 1 else f.name for f in files]
    counts = Counter(n.lower() for n in names)
    if len(counts) < len(names):
        resolved = [f.resolve() for f in files]
        root = Path(os.path.commonpath([r.parent for r in resolved]))
        for i, name in enumerate(names):
            if counts[name.lower()] > 1:
                names[i] = "__".join(resolved[i].relative_to(root).parts)
    # unique by construction: a path-made name may be another input's own name (x/b.jpg
    # and an input x__b.jpg), and file systems may ignore case: number the later ones
    taken: set[str] = set()
    for i, name in enumerate(names):
        cand, k = name, 2
        while cand.lower() in taken:
            cand, k = f"{name}-{k}", k + 1
        taken.add(cand.lower())
        names[i] = cand
    return names


@dataclass
class FileResult:
    """One image file: its prediction and the files written, or why it has none.

    Attributes:
        path: the input file.
        name: its output name (``OUT/NAME.json``, ...).
        prediction: the heads (``None`` when ``error``); ``heads`` is empty when no face
            was found (its JSON and overlay are written all the same).
        files: the paths written.
        error: why the image was not predicted (unreadable, a box off the image).
    """

    path: Path
    name: str
    prediction: ImagePrediction | None = None
    files: list[Path] = field(default_factory=list)
    error: str | None = None


def predict_files(
    predictor: Predictor,
    files: Sequence[Path],
    out: Path,
    names: Sequence[str] | None = None,
    boxes: Sequence[tuple[float, float, float, float]] | None = None,
    box_kind: str = "face",
    batch_size: int = 8,
    shown: Sequence[str] | None = None,
) -> Iterator[FileResult]:
    """Predict each image of ``files`` and write its outputs to ``out`` as ``names``
    (default :func:`output_names`), ``batch_size`` images per network batch; yields one
    :class:`FileResult` per file, in order, as each batch is done.

    ``boxes``: the same face (``box_kind="face"``) or head (``"head"``) boxes for every
    image, ``[x, y, w, h]`` pixels, instead of the detector (each checked against the
    image, :func:`check_boxes_in_image`). ``shown``: each image's name in its JSON
    (default: its path as given, :func:`~dad3dheads.io.shown_path`; a Ray worker reads an
    absolute path and names the image as the driver was given it)."""
    from .outputs import write_prediction

    if batch_size < 1:
        raise InputError(f"batch_size must be at least 1, got {batch_size}")
    names = output_names(files) if names is None else names
    if len(names) != len(files):
        raise InputError(f"{len(names)} output names for {len(files)} files")
    shown = [shown_path(f) for f in files] if shown is None else shown
    if len(shown) != len(files):
        raise InputError(f"{len(shown)} shown names for {len(files)} files")
    for start in range(0, len(files), batch_size):
        chunk = range(start, min(start + batch_size, len(files)))
        results = {i: FileResult(files[i], names[i]) for i in chunk}
        images, ok = [], []
        for i in chunk:
            try:
                image = read_image(files[i])
                if boxes:
                    check_boxes_in_image(boxes, image.shape[1], image.shape[0], files[i])
            except ValueError as exc:
                results[i].error = str(exc)
                continue
            images.append(image)
            ok.append(i)
        preds = predictor.predict_many(
            images,
            [boxes] * len(images) if boxes else None,
            [shown[i] for i in ok],
            box_kind=box_kind,
        )
        for i, image, res in zip(ok, images, preds, strict=True):
            results[i].prediction = res
            results[i].files = write_prediction(res, image, out, names[i], predictor.faces)
        yield from (results[i] for i in chunk)
