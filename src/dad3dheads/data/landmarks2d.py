"""Readers for real-photo landmark datasets: iBUG ``.pts``, 300-W folders, AFLW2000-3D, JSON.

Every reader returns :class:`LandmarkSample` records with the 68 points in the
project's pixel convention (``docs/conventions.md`` §1: origin at the
top-left CORNER of the image, pixel ``i`` covering ``[i, i + 1)``, x right,
y down) and, where the dataset has it, the head pose in the AFLW2000-3D
convention (``geometry.euler`` ``"aflw2000"``: pitch, yaw, roll in degrees).

Formats:

* **iBUG ``.pts``** (300-W, Multi-PIE order): ``version: 1``, ``n_points: 68``,
  then ``{`` 68 lines ``x y`` ``}``. The coordinates are 1-based pixel
  CENTRES (MATLAB's convention: the first pixel's centre is 1.0), so the
  corner-origin point is ``x - 0.5``.
* **300-W folders** (``--protocol ibug``): images with a ``.pts`` of the same
  stem beside them, searched recursively.
* **AFLW2000-3D** (``--protocol aflw2000-3d``): ``image00002.jpg`` with
  ``image00002.mat`` beside it; the ``.mat`` (MATLAB v5) holds ``pt3d_68``
  ``(3, 68)`` (x, y, z; x and y in image pixels) and ``Pose_Para`` ``(1, 7)``
  whose first three entries are pitch, yaw, roll in radians. Its x, y are
  used as stored, as the usual protocol compares them with predictions.
* **JSON** (``--protocol generic``, and the layout of the project's real-face
  training data): a list of ``{"image": PATH (relative to the file's folder),
  "landmarks_68": [[x, y] x 68]}`` with optional ``"visible"`` (68 booleans),
  ``"pose": {"pitch", "yaw", "roll"}`` in degrees of the AFLW2000-3D
  convention, ``"subset"``, ``"id"``, and ``"face_box"`` ``[x, y, w, h]`` (the
  face detector's box for this face, which ``dad3d dataset import-landmarks``
  adds) with ``"box_source"`` (``detector`` or ``landmarks``). Corner-origin
  pixels. A relative image path must stay inside the file's folder (or
  ``images``); an absolute one is used as given.

A file that does not match its format is an error that names it and says
what was expected; nothing is skipped silently.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..defaults import IMAGE_SUFFIXES, LANDMARK_PROTOCOLS
from ..errors import InputError

__all__ = [
    "PROTOCOLS",
    "LandmarkDataError",
    "LandmarkSample",
    "load_landmark_dataset",
    "read_aflw2000_folder",
    "read_aflw2000_mat",
    "read_ibug_folder",
    "read_landmark_json",
    "read_pts",
    "sample_to_json",
    "samples_by_id",
    "write_pts",
]

PROTOCOLS = LANDMARK_PROTOCOLS


class LandmarkDataError(InputError):
    """A landmark file that does not match its format (the message names the file)."""


@dataclass
class LandmarkSample:
    """One annotated face.

    Attributes:
        item_id: unique within its dataset (the image's relative path by default).
        image: the image file.
        landmarks: ``(68, 2)`` float64, corner-origin pixels, iBUG order.
        visible: ``(68,)`` bool, or ``None`` (all scored).
        pose_deg: ``{"pitch", "yaw", "roll"}`` in the AFLW2000-3D convention, or ``None``.
        subset: a free label (e.g. ``300w/helen/testset``).
        yaw_deg: a yaw label alone (``aflw2000`` convention, degrees), for sets such
            as AFLW that have no pitch or roll; ``None`` when absent (a full
            ``pose_deg`` carries its own yaw).
        yaw_beyond_90: the face is turned past 90 degrees and ``yaw_deg`` is only a
            lower bound on the size of its yaw.
    """

    item_id: str
    image: Path
    landmarks: np.ndarray
    visible: np.ndarray | None = None
    pose_deg: dict[str, float] | None = None
    subset: str = ""
    face_box: tuple[float, float, float, float] | None = None
    box_source: str = ""
    yaw_deg: float | None = None
    yaw_beyond_90: bool = False


def _points(value: Any, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise LandmarkDataError(f"{where}: landmarks must be 68 [x, y] numbers") from None
    if arr.shape != (68, 2) or not np.isfinite(arr).all():
        raise LandmarkDataError(
            f"{where}: expected 68 finite [x, y] landmarks, got shape {arr.shape}"
        )
    return arr


def read_pts(path: str | Path) -> np.ndarray:
    """An iBUG ``.pts`` file -> ``(68, 2)`` corner-origin pixels (``x - 0.5``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise LandmarkDataError(f"{path}: cannot read as an iBUG .pts text file ({exc})") from None
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    try:
        start, stop = lines.index("{"), lines.index("}")
    except ValueError:
        raise LandmarkDataError(f"{path}: no '{{ ... }}' block of points (iBUG .pts)") from None
    header = {ln.split(":")[0].strip(): ln.split(":", 1)[-1].strip() for ln in lines[:start]}
    n = header.get("n_points")
    rows = [ln.split() for ln in lines[start + 1 : stop]]
    if n is not None and (not n.isdigit() or int(n) != len(rows)):
        raise LandmarkDataError(f"{path}: n_points is {n} but {len(rows)} points follow")
    try:
        pts = np.array([[float(r[0]), float(r[1])] for r in rows], dtype=np.float64)
    except (ValueError, IndexError):
        raise LandmarkDataError(f"{path}: every point line must be 'x y'") from None
    if len(rows) != 68:
        raise LandmarkDataError(f"{path}: expected 68 points (iBUG order), found {len(rows)}")
    return _points(pts - 0.5, str(path))


def write_pts(path: str | Path, landmarks: np.ndarray) -> None:
    """Write ``(68, 2)`` corner-origin points as an iBUG ``.pts`` (1-based centres)."""
    pts = _points(landmarks, str(path)) + 0.5
    body = "\n".join(f"{x:.3f} {y:.3f}" for x, y in pts)
    Path(path).write_text(f"version: 1\nn_points: 68\n{{\n{body}\n}}\n")


def _image_beside(stem_path: Path) -> Path | None:
    for suffix in IMAGE_SUFFIXES:
        for cand in (stem_path.with_suffix(suffix), stem_path.with_suffix(suffix.upper())):
            if cand.is_file():
                return cand
    return None


def read_ibug_folder(folder: str | Path, images: str | Path | None = None) -> list[LandmarkSample]:
    """Every ``.pts`` under ``folder`` (recursively) with its image (same stem, beside it,
    or at the same relative path under ``images``)."""
    folder = Path(folder)
    files = sorted(folder.rglob("*.pts"))
    if not files:
        raise LandmarkDataError(f"{folder}: no .pts files found (iBUG / 300-W layout)")
    out = []
    for f in files:
        rel = f.relative_to(folder)
        img = _image_beside(f) or (_image_beside(Path(images) / rel) if images else None)
        if img is None:
            raise LandmarkDataError(
                f"{f}: no image with the same name ({', '.join(IMAGE_SUFFIXES)}) beside it"
                + (f" or under {images}" if images else "")
            )
        out.append(LandmarkSample(str(rel.with_suffix("")), img, read_pts(f)))
    return out


def _loadmat(path: Path) -> dict[str, Any]:
    import scipy.io

    try:
        return scipy.io.loadmat(str(path))
    except (OSError, ValueError, TypeError, NotImplementedError) as exc:
        raise LandmarkDataError(f"{path}: cannot read as a MATLAB v5 .mat file ({exc})") from None


def read_aflw2000_mat(path: str | Path) -> tuple[np.ndarray, dict[str, float]]:
    """An AFLW2000-3D ``.mat`` -> ``(68, 2)`` points and the pose (degrees, its convention)."""
    path = Path(path)
    mat = _loadmat(path)
    if "pt3d_68" not in mat or "Pose_Para" not in mat:
        raise LandmarkDataError(
            f"{path}: an AFLW2000-3D .mat needs pt3d_68 (3 x 68) and Pose_Para (1 x 7); "
            f"found {sorted(k for k in mat if not k.startswith('__'))}"
        )
    pts = np.asarray(mat["pt3d_68"], dtype=np.float64)
    if pts.shape == (68, 3):
        pts = pts.T
    if pts.shape[1] != 68 or pts.shape[0] < 2:
        raise LandmarkDataError(f"{path}: pt3d_68 must be 3 x 68, got {pts.shape}")
    pose = np.asarray(mat["Pose_Para"], dtype=np.float64).ravel()
    if pose.size < 3 or not np.isfinite(pose[:3]).all():
        raise LandmarkDataError(f"{path}: Pose_Para must hold pitch, yaw, roll (radians)")
    pitch, yaw, roll = (math.degrees(float(a)) for a in pose[:3])
    return _points(pts[:2].T, str(path)), {"pitch": pitch, "yaw": yaw, "roll": roll}


def read_aflw2000_folder(
    folder: str | Path, images: str | Path | None = None
) -> list[LandmarkSample]:
    """Every ``.mat`` under ``folder`` with its image (same stem, in ``images`` or beside it)."""
    folder = Path(folder)
    files = sorted(folder.glob("*.mat"))
    if not files:
        raise LandmarkDataError(f"{folder}: no .mat files found (AFLW2000-3D layout)")
    out = []
    for f in files:
        img = (_image_beside(Path(images) / f.stem) if images else None) or _image_beside(f)
        if img is None:
            raise LandmarkDataError(f"{f}: no image named {f.stem}.jpg (or .png) beside it")
        pts, pose = read_aflw2000_mat(f)
        out.append(LandmarkSample(f.stem, img, pts, pose_deg=pose, subset="aflw2000-3d"))
    return out


def read_landmark_json(path: str | Path, images: str | Path | None = None) -> list[LandmarkSample]:
    """The JSON list form (module docstring); images relative to ``images`` or the file's folder."""
    path = Path(path)
    try:
        raw = json.loads(path.read_bytes())
    except (OSError, ValueError) as exc:
        raise LandmarkDataError(f"{path}: cannot read as JSON ({exc})") from None
    if not isinstance(raw, list):
        raise LandmarkDataError(f"{path}: expected a JSON list of samples")
    base = Path(images) if images else path.parent
    out, seen = [], set()
    for k, entry in enumerate(raw):
        where = f"{path} [{k}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("image"), str):
            raise LandmarkDataError(f"{where}: each sample needs an 'image' path")
        item_id = str(entry.get("id", entry["image"]))
        if item_id in seen:
            raise LandmarkDataError(f"{where}: duplicate id {item_id!r}")
        seen.add(item_id)
        image = (base / entry["image"]).resolve()
        if not Path(entry["image"]).is_absolute() and not image.is_relative_to(base.resolve()):
            raise LandmarkDataError(f"{where}: image {entry['image']!r} lies outside {base}")
        if image.suffix.lower() not in IMAGE_SUFFIXES:  # an absolute path may name any file
            raise LandmarkDataError(
                f"{where}: image {entry['image']!r} is not an image file name "
                f"({', '.join(IMAGE_SUFFIXES)})"
            )
        face_box = entry.get("face_box")
        if face_box is not None:
            try:
                face_box = tuple(float(v) for v in face_box)
            except (TypeError, ValueError):
                face_box = ()
            if (
                len(face_box) != 4
                or not all(math.isfinite(v) for v in face_box)
                or min(face_box[2:]) <= 0
            ):
                raise LandmarkDataError(f"{where}: 'face_box' must be [x, y, w, h], w, h > 0")
        vis = entry.get("visible")
        if vis is not None:
            vis = np.asarray(vis, dtype=bool)
            if vis.shape != (68,):
                raise LandmarkDataError(f"{where}: 'visible' must be 68 booleans")
            if not vis.any():
                raise LandmarkDataError(f"{where}: 'visible' marks none of the 68 points")
        pose = entry.get("pose")
        if pose is not None:
            try:
                pose = {k2: float(pose[k2]) for k2 in ("pitch", "yaw", "roll")}
            except (KeyError, TypeError, ValueError):
                raise LandmarkDataError(
                    f"{where}: 'pose' must be {{pitch, yaw, roll}} in degrees"
                ) from None
        yaw = entry.get("yaw")
        if yaw is not None and (
            not isinstance(yaw, int | float) or isinstance(yaw, bool) or not math.isfinite(yaw)
        ):
            raise LandmarkDataError(f"{where}: 'yaw' must be a number of degrees")
        points = _points(entry.get("landmarks_68"), where)
        shown = points if vis is None else points[vis]
        if len(shown) > 1 and (np.ptp(shown, axis=0) <= 0).any():
            raise LandmarkDataError(
                f"{where}: the landmarks span no area (every point on one line or one pixel)"
            )
        out.append(
            LandmarkSample(
                item_id,
                image,
                points,
                visible=vis,
                pose_deg=pose,
                subset=str(entry.get("subset", "")),
                face_box=face_box,
                box_source=str(entry.get("box_source", "")),
                yaw_deg=None if yaw is None else float(yaw),
                yaw_beyond_90=bool(entry.get("yaw_beyond_90", False)),
            )
        )
    return out


def sample_to_json(sample: LandmarkSample) -> dict[str, Any]:
    """The JSON form of a sample (absolute image path), as :func:`read_landmark_json` reads it."""
    out: dict[str, Any] = {
        "id": sample.item_id,
        "image": str(Path(sample.image).resolve()),
        "landmarks_68": np.round(sample.landmarks, 3).tolist(),
        "subset": sample.subset,
    }
    if sample.visible is not None:
        out["visible"] = [bool(v) for v in sample.visible]
    if sample.pose_deg is not None:
        out["pose"] = {k: round(float(v), 4) for k, v in sample.pose_deg.items()}
    if sample.face_box is not None:
        out["face_box"] = [round(float(v), 2) for v in sample.face_box]
        out["box_source"] = sample.box_source
    if sample.yaw_deg is not None:
        out["yaw"] = round(float(sample.yaw_deg), 4)
        out["yaw_beyond_90"] = bool(sample.yaw_beyond_90)
    return out


def load_landmark_dataset(
    protocol: str, gt: str | Path, images: str | Path | None = None, split: str = "all"
) -> list[LandmarkSample]:
    """Samples of a ``protocol`` (:data:`PROTOCOLS`) dataset.

    ``generic``: ``gt`` is a JSON file (module docstring). ``ibug``: a JSON file
    of that form or a folder of ``.pts`` files. ``aflw2000-3d``: the folder of
    ``.mat`` files (images beside them or in ``images``). ``aflw21``: AFLW's
    21-point JSON Lines file (:mod:`dad3dheads.data.aflw21`), its ``split``
    (``train``, ``val`` or ``all``; the other protocols take only ``all``).
    """
    gt = Path(gt)
    if protocol not in PROTOCOLS:
        raise InputError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    if not gt.exists():
        raise LandmarkDataError(f"{gt}: no such file or folder")
    if split != "all" and protocol != "aflw21":
        raise InputError(f"a split ({split!r}) is only chosen with --protocol aflw21")
    if protocol == "aflw21":
        from .aflw21 import read_aflw21

        if gt.is_dir():
            raise LandmarkDataError(f"{gt}: --protocol aflw21 expects its annotations file")
        samples = read_aflw21(gt, split, images)
    elif protocol == "aflw2000-3d":
        if not gt.is_dir():
            raise LandmarkDataError(
                f"{gt}: --protocol aflw2000-3d expects the folder of .mat files"
            )
        samples = read_aflw2000_folder(gt, images)
    elif gt.is_dir():
        if protocol != "ibug":
            raise LandmarkDataError(f"{gt}: --protocol generic expects a JSON file")
        samples = read_ibug_folder(gt, images)
    else:
        samples = read_landmark_json(gt, images)
    if not samples:
        raise LandmarkDataError(f"{gt}: no faces (expected at least one annotated face)")
    missing = [s.image for s in samples if not s.image.is_file()]
    if missing:
        raise LandmarkDataError(f"{gt}: {len(missing)} images are missing, e.g. {missing[0]}")
    return samples


def samples_by_id(samples: Iterable[LandmarkSample]) -> dict[str, LandmarkSample]:
    return {s.item_id: s for s in samples}


class Landmark2DDataset:
    """2D-only training / validation samples: head crops with their 68 landmarks.

    The crop is the dataset's evaluation preprocessing
    (:class:`~dad3dheads.data.torch_dataset.DAD3DHeadsDataset`, ``train=False``)
    of the head box that the face box gives
    (:func:`~dad3dheads.data.boxes.face_to_head_box`): the detector's box where
    the sample has one (``face_box``, from ``dad3d dataset import-landmarks``),
    else the one its landmarks give (:func:`~dad3dheads.data.boxes.landmarks_to_face_box`).
    So the network sees real faces framed as ``dad3d predict`` frames them.

    Per sample: ``image`` ``(3, S, S)`` in [0, 1] (not normalised), ``crop``
    ``(5,)``, ``bbox`` (the head box), ``image_size`` ``(W, H)``,
    ``landmarks_crop`` ``(68, 2)`` crop pixels, ``landmarks_image`` ``(68, 2)``,
    ``point_weight`` ``(68,)``: the annotation's visibility times
    ``jaw_weight`` on the jaw line (points 0-16, which a 2D dataset draws on the
    silhouette, not on fixed points of the skin as a head model's are);
    ``yaw`` (radians, our ``dad3d`` convention: minus the label's ``aflw2000``
    yaw), ``yaw_weight`` (1 where the sample has a yaw label alone, else 0) and
    ``yaw_beyond`` (1 for a face past 90 degrees, whose yaw is a lower bound).
    """

    def __init__(
        self, samples: list[LandmarkSample], image_size: int, jaw_weight: float = 1.0
    ) -> None:
        if not 0.0 <= jaw_weight <= 1.0:
            raise InputError(f"jaw_weight must be in [0, 1], got {jaw_weight}")
        self.samples = samples
        self.image_size = image_size
        self.jaw_weight = jaw_weight
        self.item_ids = [s.item_id for s in samples]

    def __len__(self) -> int:
        return len(self.samples)

    def head_box(self, sample: LandmarkSample) -> tuple[float, float, float, float]:
        from .boxes import face_to_head_box, landmarks_to_face_box

        face = sample.face_box or landmarks_to_face_box(sample.landmarks)
        return face_to_head_box(face)

    def __getitem__(self, index: int) -> dict[str, Any]:
        import torch

        from ..preprocess import head_crop
        from .images import load_rgb
        from .torch_dataset import crop_transform_to_tensor

        s = self.samples[index]
        # the stored pixels, in which the landmarks are given (no EXIF turn)
        image = load_rgb(s.image, exif_orientation=False)
        H, W = image.shape[:2]
        head = self.head_box(s)
        pixels, T = head_crop(image, head, self.image_size)
        crop = pixels.transpose(2, 0, 1)
        pts = torch.as_tensor(s.landmarks, dtype=torch.float64)
        weight = np.ones(68) if s.visible is None else np.asarray(s.visible, np.float64)
        weight[:17] *= self.jaw_weight
        # a yaw label alone (AFLW): ours is about minus the aflw2000 yaw (docs/conventions.md §7)
        yaw = 0.0 if s.yaw_deg is None else -math.radians(s.yaw_deg)
        return {
            "yaw": torch.tensor(yaw, dtype=torch.float32),
            "yaw_weight": torch.tensor(float(s.yaw_deg is not None)),
            "yaw_beyond": torch.tensor(float(s.yaw_beyond_90)),
            "item_id": s.item_id,
            "image": torch.from_numpy(np.ascontiguousarray(crop)),
            "crop": crop_transform_to_tensor(T),
            "bbox": torch.tensor(head, dtype=torch.float64),
            "image_size": torch.tensor([W, H], dtype=torch.float64),
            "landmarks_crop": T.apply(pts).float(),
            "landmarks_image": pts.float(),
            "point_weight": torch.as_tensor(weight, dtype=torch.float32),
        }
