"""Stirling/ESRC (Feng et al., FG 2018, "Evaluation of dense 3D reconstruction from 2D
face images in the wild"): its files and its evaluation.

**Dataset layout** (as distributed for the FG2018 challenge; ROOT may hold the
folders directly or one level down, e.g. ``images/``)::

    Subset_2D_FG2018/HQ/<image>.jpg, Subset_2D_FG2018/LQ/<image>.jpg
    F_3D_N/<ID>_N.obj, M_3D_N/<ID>_N.obj          the neutral 3dMD scans (mm)
    annotations/F_3D_N/<ID>_N.lnd, annotations/M_3D_N/<ID>_N.lnd   their 7 landmarks

An image belongs to the subject ``ID`` = its name up to the first ``_``
(case-insensitive), whose scan is ``<ID>_N.obj``. A ``.lnd`` file holds 7
lines ``k x y z`` in the order of :mod:`.landmarks`. Images are grouped by
quality (their folder: HQ or LQ) and by view, frontal or side: a views file
(``--views``, lines ``<image name> frontal|side``) says which; without one an
image whose name has a ``_frontal`` / ``_front`` or ``_side`` / ``_profile``
part is placed by it, and any other only counts in its quality's ``all`` row.

**Predictions** (``dad3d predict --for stirling``):
``PRED/<HQ|LQ>/<image stem>.obj`` (or ``.ply``) with ``<image stem>.npy``
(or ``.txt``), the 7 landmarks.

**Evaluation** (:mod:`.shape`), by default the released FG2018 script's
protocol (``compute_vertices_to_mesh_distances.py``, as fixed upstream in 2018):
the scan cropped to the sphere ``radius = 1.2 (outer-eye distance + nose
length) / 2`` about the face; the prediction aligned by its 7 landmarks only
(similarity, best orthogonal matrix); the distances ``d`` from the cropped scan
vertices to the aligned mesh surface, in mm (the scans' unit: the similarity
absorbs the prediction's units, so nothing else normalises them).
``refine="rigid"`` (the paper's text: rigid ICP on the cropped scan, the landmark
scale kept) or ``"similarity"`` refines the alignment on the scan.

Two sets of figures per quality (HQ, LQ, all) and view (frontal, side, all): the
per-image 3D-RMSE, ``sqrt(mean d^2)``, its mean and standard deviation over the
images; and the median, mean and standard deviation of all the rows' distances
pooled, the figures of the paper's table and of the RingNet line of papers (and
of NoW's ``cumulative_errors.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import read_text
from .landmarks import read_landmark_array, read_lnd
from .meshio import read_mesh
from .report import EvaluationResult
from .shape import ShapeSettings, distance_stats, parallel_map, score_scan

__all__ = [
    "STIRLING_CROP_FACTOR",
    "StirlingImage",
    "StirlingLayout",
    "read_views",
    "score_stirling",
]

STIRLING_CROP_FACTOR = 1.2
QUALITIES = ("HQ", "LQ")
VIEWS = ("frontal", "side")
_VIEW_WORDS = {"frontal": "frontal", "front": "frontal", "side": "side", "profile": "side"}
_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")


@dataclass(frozen=True)
class StirlingImage:
    """One 2D image of the FG2018 subset."""

    path: Path
    quality: str

    @property
    def subject(self) -> str:
        return self.path.stem.split("_")[0].upper()

    @property
    def id(self) -> str:
        return f"{self.quality}/{self.path.stem}"


@dataclass(frozen=True)
class StirlingLayout:
    """Where the images, scans and landmark files are."""

    images_dir: Path
    scans: dict[str, Path]  # subject id (upper case) -> scan
    landmarks: dict[str, Path]  # subject id -> .lnd

    @classmethod
    def find(cls, root: str | Path, need_scans: bool = True) -> StirlingLayout:
        base = Path(root)
        if not base.is_dir():
            raise InputError(f"{base}: no such Stirling/ESRC dataset folder")
        subsets = [
            p
            for p in [base, *base.iterdir(), *base.glob("*/*")]
            if p.is_dir() and p.name.endswith("Subset_2D_FG2018")
        ]
        if not subsets:
            raise InputError(
                f"{base}: no Subset_2D_FG2018 folder (with HQ/ and LQ/) here or two levels down"
            )
        scans, lnds = {}, {}
        for p in sorted(base.rglob("*_N.obj")):
            if p.parent.name.upper() in ("F_3D_N", "M_3D_N"):
                scans[p.stem[:-2].upper()] = p
        for p in sorted(base.rglob("*_N.lnd")):
            lnds[p.stem[:-2].upper()] = p
        if need_scans and not scans:
            raise InputError(f"{base}: no scans (F_3D_N/<ID>_N.obj or M_3D_N/<ID>_N.obj)")
        return cls(subsets[0], scans, lnds)

    def images(self) -> list[StirlingImage]:
        out = []
        for q in QUALITIES:
            folder = self.images_dir / q
            if folder.is_dir():
                out += [
                    StirlingImage(p, q)
                    for p in sorted(folder.iterdir())
                    if p.suffix.lower() in _IMAGE_SUFFIXES
                ]
        if not out:
            raise InputError(f"{self.images_dir}: no images in HQ/ or LQ/")
        return out

    def scan(self, subject: str) -> tuple[Path, Path]:
        if subject not in self.scans or subject not in self.landmarks:
            raise InputError(
                f"no scan and landmarks for subject {subject} ({subject}_N.obj, {subject}_N.lnd)"
            )
        return self.scans[subject], self.landmarks[subject]


def read_views(path: str | Path) -> dict[str, str]:
    """A views file: ``<image name> <frontal|side>`` per line (comma or space separated;
    the name with or without its extension)."""
    p = Path(path)
    lines = read_text(p, "the views file").splitlines()
    out = {}
    for n, line in enumerate(lines, 1):
        parts = line.replace(",", " ").split()
        if not parts or parts[0].startswith("#"):
            continue
        if len(parts) != 2 or parts[1].lower() not in VIEWS:
            raise InputError(f"{p}:{n}: expected '<image name> frontal|side', got {line.strip()!r}")
        out[Path(parts[0]).stem] = parts[1].lower()
    return out


def view_of(image: StirlingImage, views: dict[str, str] | None) -> str | None:
    """The image's view from ``views``, else from its name's parts, else ``None``."""
    if views is not None and image.path.stem in views:
        return views[image.path.stem]
    for part in image.path.stem.lower().split("_")[1:]:
        if part in _VIEW_WORDS:
            return _VIEW_WORDS[part]
    return None


@dataclass(frozen=True)
class _Job:
    image: StirlingImage
    scan: Path
    lnd: Path
    mesh: Path
    landmarks: Path
    settings: ShapeSettings


def _score_one(
    job: _Job,
) -> tuple[StirlingImage, dict[str, Any] | None, np.ndarray | None, str]:
    try:
        scan = read_mesh(job.scan)
        mesh = read_mesh(job.mesh)
        res = score_scan(
            scan.vertices,
            read_lnd(job.lnd),
            mesh.vertices,
            mesh.faces,
            read_landmark_array(job.landmarks),
            job.settings,
            str(job.mesh),
        )
    except InputError as exc:
        return job.image, None, None, str(exc)
    st = res.stats()
    row = {
        "rmse_mm": st["rmse"],
        "mean_mm": st["mean"],
        "median_mm": st["median"],
        "vertices": int(res.distances.size),
        "landmark_rms_mm": res.landmark_rms,
        "refine_steps": res.iterations,
    }
    return job.image, row, res.distances.astype(np.float32), ""


def _prediction(pred: Path, image: StirlingImage) -> tuple[Path | None, Path | None]:
    folder = pred / image.quality
    stem = image.path.stem
    mesh = next(
        (folder / f"{stem}{s}" for s in (".obj", ".ply") if (folder / f"{stem}{s}").is_file()), None
    )
    lmk = next(
        (folder / f"{stem}{s}" for s in (".npy", ".txt") if (folder / f"{stem}{s}").is_file()), None
    )
    return mesh, lmk


def score_stirling(
    root: str | Path,
    predictions: str | Path,
    *,
    views: dict[str, str] | None = None,
    refine: str = "none",
    crop_factor: float = STIRLING_CROP_FACTOR,
    workers: int = 1,
) -> EvaluationResult:
    """Score ``predictions`` on Stirling/ESRC's FG2018 subset (module docstring)."""
    layout = StirlingLayout.find(root)
    pred = Path(predictions)
    if not pred.is_dir():
        raise InputError(f"{pred}: no such predictions folder")
    settings = ShapeSettings(crop_factor, refine)
    images = layout.images()
    jobs, missing, excluded = [], [], []
    for im in images:
        if im.subject not in layout.scans or im.subject not in layout.landmarks:
            excluded.append({"id": im.id, "reason": f"no scan or .lnd of subject {im.subject}"})
            continue
        mesh, lmk = _prediction(pred, im)
        if mesh is None or lmk is None:
            missing.append(im.id)
            continue
        scan, lnd = layout.scan(im.subject)
        jobs.append(_Job(im, scan, lnd, mesh, lmk, settings))
    rows = []
    pooled: dict[tuple[str, str], list[np.ndarray]] = {}
    for im, row, dist, err in parallel_map(_score_one, jobs, workers):
        if row is None or dist is None:
            excluded.append({"id": im.id, "reason": err})
            continue
        view = view_of(im, views) or ""
        rows.append({"id": im.id, "quality": im.quality, "view": view, **row})
        pooled.setdefault((im.quality, view), []).append(dist)
    groups = _groups(pooled)
    return EvaluationResult(
        benchmark="stirling",
        settings={
            "crop_factor": crop_factor,
            "refine": refine,
            "error": "per-image 3D-RMSE (mm), mean and std over images; and the median, "
            "mean and std of a row's distances pooled over its images",
        },
        tables={
            # first: the figures the paper's table and RingNet-style papers report
            "distances pooled over a row's images (mm): median / mean / std": _pooled_table(groups),
            "3D-RMSE (mm), mean / std over images": _table(rows),
        },
        per_sample=rows,
        counts={
            "images": len(images),
            "scored": len(rows),
            "missing": len(missing),
            "not scored": len(excluded),
        },
        missing=missing,
        excluded=excluded,
        curves={k: groups[k][1] for k in ("all all", "HQ all", "LQ all") if groups[k][1].size},
    )


def _row_names() -> list[tuple[str, str]]:
    return [(q, v) for q in (*QUALITIES, "all") for v in (*VIEWS, "all")]


def _groups(pooled: dict[tuple[str, str], list[np.ndarray]]) -> dict[str, tuple[int, np.ndarray]]:
    """Per table row (``"<quality> <view>"``): its images and their distances pooled."""
    out = {}
    for q, v in _row_names():
        parts = [
            d
            for (quality, view), ds in pooled.items()
            if (q == "all" or quality == q) and (v == "all" or view == v)
            for d in ds
        ]
        dist = np.concatenate(parts) if parts else np.zeros(0, np.float32)
        out[f"{q} {v}"] = (len(parts), dist)
    return out


def _pooled_table(groups: dict[str, tuple[int, np.ndarray]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name, (count, dist) in groups.items():
        if count or name.endswith(" all"):
            st = distance_stats(dist)
            out[name] = {
                "median_mm": st["median"],
                "mean_mm": st["mean"],
                "std_mm": st["std"],
                "images": count,
                "vertices": int(dist.size),
            }
    return out


def _table(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for q, v in _row_names():
        sel = [
            float(r["rmse_mm"])
            for r in rows
            if (q == "all" or r["quality"] == q) and (v == "all" or r["view"] == v)
        ]
        if sel or v == "all":
            a = np.asarray(sel)
            out[f"{q} {v}"] = {
                "mean_mm": float(a.mean()) if a.size else float("nan"),
                "std_mm": float(a.std()) if a.size else float("nan"),
                "images": int(a.size),
            }
    return out
