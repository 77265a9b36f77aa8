"""The 7 face landmarks the NoW and Stirling/ESRC protocols align with, and their files.

Both protocols align a predicted mesh to a scan by the same 7 points, in this
order (the order of NoW's ``.pp`` files, of the FG2018 ``.lnd`` files, and of
the ``.npy`` / ``.txt`` landmark files both evaluators read for a prediction):

==  ==========================  ==============
 #  point                       iBUG-68 index
==  ==========================  ==============
 0  right eye, outer corner     36
 1  right eye, inner corner     39
 2  left eye, inner corner      42
 3  left eye, outer corner      45
 4  nose bottom (subnasale)     33
 5  right mouth corner          48
 6  left mouth corner           54
==  ==========================  ==============

"Right" is the subject's right (the left of the image of a frontal face). The
fifth point is the bottom of the nose, where the septum meets the upper lip
(the NoW code calls it ``nose_bottom`` and builds its face crop from it; the
FG2018 README "the nose-bottom"), i.e. iBUG point 33, not the tip (30): the
tip lies some 15-20 mm in front of it. These are the same 7 points as the
DAD-3DHeads benchmark's alignment keypoints (``headmodel.ALIGNMENT_KEYPOINTS_68``).

On a head model the 7 points are taken from its own 68-landmark embedding
(a triangle and barycentric weights per landmark): the open model's, or, for
FLAME, the authors' static/dynamic embedding (``--assets DIR``), so a FLAME
user's own meshes get the landmarks FLAME's embedding defines
(:func:`landmarks_from_embedding`).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import NPY_ERRORS

__all__ = [
    "NOW_LANDMARKS_68",
    "NOW_LANDMARK_NAMES",
    "landmarks_from_embedding",
    "read_landmark_array",
    "read_lnd",
    "read_pp",
]

NOW_LANDMARKS_68 = (36, 39, 42, 45, 33, 48, 54)
NOW_LANDMARK_NAMES = (
    "right eye outer corner",
    "right eye inner corner",
    "left eye inner corner",
    "left eye outer corner",
    "nose bottom",
    "right mouth corner",
    "left mouth corner",
)

_POINT = re.compile(r"<point\b([^>]*)>", re.IGNORECASE)
_ATTR = re.compile(r"(\w+)\s*=\s*[\"']([^\"']*)[\"']")


def landmarks_from_embedding(
    vertices: np.ndarray,
    faces: np.ndarray,
    face_index: np.ndarray,
    barycentric: np.ndarray,
    indices: tuple[int, ...] = NOW_LANDMARKS_68,
) -> np.ndarray:
    """The ``(len(indices), 3)`` landmarks of a mesh from a 68-landmark embedding.

    Args:
        vertices: ``(V, 3)`` the mesh (any units, any pose).
        faces: ``(F, 3)`` its triangles.
        face_index: ``(68,)`` the embedding's triangle per landmark.
        barycentric: ``(68, 3)`` its weights.
        indices: which of the 68 (default: the NoW 7, in their order).
    """
    v = np.asarray(vertices, np.float64)
    fi = np.asarray(face_index, np.int64)[list(indices)]
    w = np.asarray(barycentric, np.float64)[list(indices)]
    corners = v[np.asarray(faces, np.int64)[fi]]  # (7, 3, 3)
    return np.einsum("lk,lkd->ld", w, corners)


def _check7(points: np.ndarray, path: Path, what: str) -> np.ndarray:
    if points.shape != (7, 3) or not np.isfinite(points).all():
        raise InputError(
            f"{path}: expected the 7 landmarks ({', '.join(NOW_LANDMARK_NAMES)}) as 7 finite "
            f"3D points in {what}, got shape {points.shape}"
        )
    return points


def read_pp(path: str | Path) -> np.ndarray:
    """The 7 points of a MeshLab picked-points (``.pp``) file, in file order.

    Read as text (each ``<point x=".." y=".." z=".." .../>`` element, attributes
    in any order), not by an XML parser, so a hostile file cannot expand
    entities; a file without exactly 7 points is refused.
    """
    p = Path(path)
    try:
        text = p.read_text(errors="replace")
    except OSError as exc:
        raise InputError(f"{p}: cannot read the landmark file ({exc.strerror})") from None
    rows = []
    for m in _POINT.finditer(text):
        attrs = {k.lower(): v for k, v in _ATTR.findall(m.group(1))}
        try:
            rows.append([float(attrs[c]) for c in "xyz"])
        except (KeyError, ValueError):
            raise InputError(
                f"{p}: a <point> element without numeric x, y and z attributes: {m.group(0)[:80]!r}"
            ) from None
    return _check7(np.asarray(rows, np.float64).reshape(-1, 3), p, "<point> elements")


def read_lnd(path: str | Path) -> np.ndarray:
    """The 7 points of an FG2018 / Stirling ``.lnd`` file: lines ``k x y z`` (``k`` = 1..7)
    or ``x y z``, separated by spaces or commas."""
    p = Path(path)
    rows = []
    for n, line in enumerate(_lines(p), 1):
        parts = line.replace(",", " ").split()
        if not parts:
            continue
        try:
            values = [float(v) for v in parts]
        except ValueError:
            raise InputError(f"{p}:{n}: expected numbers, got {line.strip()!r}") from None
        if len(values) not in (3, 4):
            raise InputError(f"{p}:{n}: expected 'k x y z' or 'x y z', got {line.strip()!r}")
        rows.append(values[-3:])
    return _check7(np.asarray(rows, np.float64).reshape(-1, 3), p, "lines of 'k x y z'")


def read_landmark_array(path: str | Path) -> np.ndarray:
    """A prediction's 7 landmarks: a ``.npy`` array ``(7, 3)`` or ``(1, 7, 3)`` (the shape
    of the 7-point files NoW submissions save, one batch of one), or a ``.txt`` file of 7
    lines of 3 numbers (spaces or commas), as the NoW evaluator reads them."""
    p = Path(path)
    if p.suffix.lower() == ".npy":
        try:
            arr = np.load(p, allow_pickle=False)
        except NPY_ERRORS as exc:
            raise InputError(f"{p}: not a readable .npy array ({exc or 'empty'})") from None
        if arr.dtype.kind not in "biuf":  # strings, dates, ...: not coordinates
            raise InputError(f"{p}: expected a (7, 3) array of numbers, got dtype {arr.dtype}")
        if arr.shape == (1, 7, 3):
            arr = arr[0]
        return _check7(np.asarray(arr, np.float64), p, "a (7, 3) or (1, 7, 3) array")
    rows = []
    for n, line in enumerate(_lines(p), 1):
        parts = line.replace(",", " ").split()
        if not parts:
            continue
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise InputError(f"{p}:{n}: expected 3 numbers, got {line.strip()!r}") from None
    try:
        arr = np.asarray(rows, np.float64)
    except ValueError:
        raise InputError(f"{p}: lines with different numbers of values") from None
    return _check7(arr, p, "7 lines of 3 numbers")


def _lines(path: Path) -> list[str]:
    try:
        return path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the landmark file ({exc.strerror})") from None
