"""The NoW challenge (Sanyal et al., CVPR 2019): its files and its evaluation.

**Dataset layout** (``NoW_Dataset/final_release_version``; ROOT may be that
folder or one that holds ``NoW_Dataset``)::

    iphone_pictures/<subject>/<challenge>/<image>.jpg
    detected_face/<subject>/<challenge>/<image>.npy   face boxes (left, right, top, bottom)
    scans/<subject>/<scan>.obj                        one neutral scan per subject
    scans_lmks_onlypp/<subject>/<scan>_picked_points.pp   its 7 landmarks (MeshLab)
    imagepathsvalidation.txt, imagepathstest.txt      the image lists

An image list holds one ``<subject>/<challenge>/<image>.jpg`` per line (the
last three path parts count, as in the official code). The challenges are
``multiview_neutral``, ``multiview_expressions``, ``multiview_occlusions`` and
``selfie``; scans (and so scores) exist for the validation subjects.

**Predictions** (as the official evaluator and ``dad3d predict --for now``
lay them out): ``PRED/<subject>/<challenge>/<image stem>.obj`` (or ``.ply``)
with its 7 landmarks in ``<image stem>.npy`` (or ``.txt``), in the order of
:mod:`.landmarks`. A mesh without a landmark file gets its landmarks from the
head model's embedding when one is given (its topology must match).

**Evaluation** (:mod:`.shape`): the scan cropped to a sphere of radius
``1.4 (outer-eye distance + nose length) / 2`` about the face, the prediction
aligned by the 7 landmarks (similarity, best orthogonal matrix), the alignment
refined with scale on the cropped scan's scan-to-mesh distance, then the
distance of every cropped scan vertex to the mesh surface. As the official
``cumulative_errors.py``, median, mean and standard deviation are taken over
ALL the distances of a set of images pooled together, in mm (the scans'
units), overall, per challenge and per view (the three multi-view challenges
against the selfies).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import read_text
from .landmarks import landmarks_from_embedding, read_landmark_array, read_pp
from .meshio import read_mesh
from .report import EvaluationResult
from .shape import ShapeSettings, distance_stats, parallel_map, score_scan

__all__ = [
    "NOW_CHALLENGES",
    "NowImage",
    "NowLayout",
    "find_prediction",
    "read_image_list",
    "score_now",
]

#: challenge folder -> (condition, view)
NOW_CHALLENGES = {
    "multiview_neutral": ("neutral", "multiview"),
    "multiview_expressions": ("expression", "multiview"),
    "multiview_occlusions": ("occluded", "multiview"),
    "selfie": ("selfie", "selfie"),
}
NOW_CROP_FACTOR = 1.4
_LISTS = {"val": "imagepathsvalidation.txt", "test": "imagepathstest.txt"}


@dataclass(frozen=True)
class NowImage:
    """One image of an image list."""

    subject: str
    challenge: str
    name: str  # the file name, e.g. IMG_0101.jpg

    @property
    def id(self) -> str:
        return f"{self.subject}/{self.challenge}/{Path(self.name).stem}"

    @property
    def condition(self) -> str:
        return NOW_CHALLENGES[self.challenge][0]

    @property
    def view(self) -> str:
        return NOW_CHALLENGES[self.challenge][1]


@dataclass(frozen=True)
class NowLayout:
    """Where a NoW dataset's folders are."""

    root: Path

    @classmethod
    def find(cls, root: str | Path) -> NowLayout:
        """ROOT itself, or ``ROOT/NoW_Dataset/final_release_version``, or
        ``ROOT/final_release_version``: the first that holds ``scans`` or ``iphone_pictures``."""
        base = Path(root)
        if not base.is_dir():
            raise InputError(f"{base}: no such NoW dataset folder")
        for cand in (
            base,
            base / "final_release_version",
            base / "NoW_Dataset" / "final_release_version",
        ):
            if (cand / "scans").is_dir() or (cand / "iphone_pictures").is_dir():
                return cls(cand)
        raise InputError(
            f"{base}: not a NoW dataset folder (expected 'scans/' and 'scans_lmks_onlypp/', "
            "or 'iphone_pictures/', here or in NoW_Dataset/final_release_version)"
        )

    def image_list(self, split: str) -> Path:
        """The split's list file, in ROOT or a folder above it (up to two levels)."""
        name = _LISTS[split]
        for folder in (self.root, self.root.parent, self.root.parent.parent):
            if (folder / name).is_file():
                return folder / name
        raise InputError(
            f"{self.root}: no {name} here or in the two folders above (download it from the "
            "NoW website, or give --image-list)"
        )

    def image(self, item: NowImage) -> Path:
        return self.root / "iphone_pictures" / item.subject / item.challenge / item.name

    def face_box(self, item: NowImage) -> Path:
        return (
            self.root
            / "detected_face"
            / item.subject
            / item.challenge
            / f"{Path(item.name).stem}.npy"
        )

    def scan(self, subject: str) -> tuple[Path, Path]:
        """The subject's scan (``.obj``) and landmark (``.pp``) files."""
        scans = sorted((self.root / "scans" / subject).glob("*.obj"))
        pps = sorted((self.root / "scans_lmks_onlypp" / subject).glob("*.pp"))
        if not scans or not pps:
            raise InputError(
                f"{self.root}: no scan of {subject} (expected scans/{subject}/*.obj and "
                f"scans_lmks_onlypp/{subject}/*.pp; scans exist for the validation subjects)"
            )
        return scans[0], pps[0]

    def all_images(self) -> list[NowImage]:
        """Every image under ``iphone_pictures`` (for prediction), sorted."""
        pics = self.root / "iphone_pictures"
        out = []
        for p in sorted(pics.glob("*/*/*")):
            if p.suffix.lower() in (".jpg", ".jpeg", ".png") and p.parent.name in NOW_CHALLENGES:
                out.append(NowImage(p.parent.parent.name, p.parent.name, p.name))
        if not out:
            raise InputError(f"{pics}: no images in <subject>/<challenge>/ folders")
        return out


def read_image_list(path: str | Path) -> list[NowImage]:
    """The images of a NoW list file (``.../<subject>/<challenge>/<image>`` per line)."""
    p = Path(path)
    lines = read_text(p, "the image list").splitlines()
    out = []
    for n, line in enumerate(lines, 1):
        parts = [s for s in line.strip().replace("\\", "/").split("/") if s]
        if not parts:
            continue
        if len(parts) < 3 or parts[-2] not in NOW_CHALLENGES:
            raise InputError(
                f"{p}:{n}: expected <subject>/<challenge>/<image> with a challenge among "
                f"{', '.join(NOW_CHALLENGES)}, got {line.strip()!r}"
            )
        out.append(NowImage(parts[-3], parts[-2], parts[-1]))
    if not out:
        raise InputError(f"{p}: the image list is empty")
    return out


def find_prediction(pred_root: Path, item: NowImage) -> tuple[Path | None, Path | None]:
    """The prediction's mesh and landmark files (``None`` where absent)."""
    folder = pred_root / item.subject / item.challenge
    stem = Path(item.name).stem
    mesh = next(
        (folder / f"{stem}{s}" for s in (".obj", ".ply") if (folder / f"{stem}{s}").is_file()), None
    )
    lmk = next(
        (folder / f"{stem}{s}" for s in (".npy", ".txt") if (folder / f"{stem}{s}").is_file()), None
    )
    return mesh, lmk


@dataclass(frozen=True)
class _Job:
    item: NowImage
    scan: Path
    scan_landmarks: Path
    mesh: Path
    landmarks: Path | None
    embedding: tuple[np.ndarray, np.ndarray] | None
    settings: ShapeSettings


#: the most vertices a predicted mesh may have (FLAME has 5,023, a dense scan-like
#: prediction a few hundred thousand), and how long its median edge may be against the
#: mesh's own extent: a surface's triangles are small, random triangles span the mesh
MAX_MESH_VERTICES = 500_000
MAX_MEDIAN_EDGE = 0.1


def check_surface_mesh(vertices: np.ndarray, faces: np.ndarray, path: Path) -> None:
    """An ``InputError`` naming ``path`` for a mesh that is not a surface the exact
    distances can be measured to in reasonable time: too many vertices, or triangles
    that span the mesh (their median edge over a tenth of its bounding-box diagonal)."""
    if len(vertices) > MAX_MESH_VERTICES:
        raise InputError(
            f"{path}: {len(vertices):,} vertices, more than the {MAX_MESH_VERTICES:,} a "
            "predicted face mesh may have"
        )
    if len(faces) == 0:
        raise InputError(f"{path}: the mesh has no triangles")
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    diag = float(np.linalg.norm(v.max(0) - v.min(0)))
    edges = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1)
    if diag > 0 and float(np.median(edges)) > MAX_MEDIAN_EDGE * diag:
        raise InputError(
            f"{path}: not a surface mesh: its median triangle edge is "
            f"{np.median(edges) / diag:.0%} of the mesh's size (a face mesh's is about 1 %)"
        )


def _score_one(job: _Job) -> tuple[NowImage, np.ndarray | None, dict[str, Any]]:
    """One image: (its item, the distances or None, its row or its error)."""
    try:
        scan = read_mesh(job.scan)
        scan_lm = read_pp(job.scan_landmarks)
        mesh = read_mesh(job.mesh)
        check_surface_mesh(mesh.vertices, mesh.faces, job.mesh)
        if job.landmarks is not None:
            lm = read_landmark_array(job.landmarks)
        elif job.embedding is not None:
            lm = _embedded(mesh.vertices, mesh.faces, job.embedding, job.mesh)
        else:
            raise InputError(
                f"{job.mesh}: no landmark file beside it ({Path(job.mesh).stem}.npy or .txt); "
                "give --head-model or --assets to take them from the head model's embedding"
            )
        res = score_scan(
            scan.vertices, scan_lm, mesh.vertices, mesh.faces, lm, job.settings, str(job.mesh)
        )
    except InputError as exc:
        return job.item, None, {"error": str(exc)}
    row: dict[str, Any] = {
        "id": job.item.id,
        "condition": job.item.condition,
        "view": job.item.view,
    }
    row.update({f"{k}_mm": v for k, v in res.stats().items()})
    row.update(
        vertices=int(res.distances.size),
        landmark_rms_mm=res.landmark_rms,
        scale=res.transform.scale,
        refine_steps=res.iterations,
    )
    return job.item, res.distances.astype(np.float32), row


def _embedded(
    vertices: np.ndarray, faces: np.ndarray, embedding: tuple[np.ndarray, np.ndarray], path: Path
) -> np.ndarray:
    face_index, bary = embedding
    if face_index.max() >= faces.shape[0]:
        raise InputError(
            f"{path}: the head model's landmark embedding indexes triangle {face_index.max()}, "
            f"the mesh has {faces.shape[0]}: not the head model's topology"
        )
    return landmarks_from_embedding(vertices, faces, face_index, bary)


def score_now(
    root: str | Path,
    predictions: str | Path,
    *,
    images: list[NowImage] | None = None,
    split: str = "val",
    embedding: tuple[np.ndarray, np.ndarray] | None = None,
    refine: str = "similarity",
    crop_factor: float = NOW_CROP_FACTOR,
    workers: int = 1,
) -> EvaluationResult:
    """Score ``predictions`` on a NoW split (or on ``images``) by the NoW protocol.

    Args:
        root: the dataset folder (:meth:`NowLayout.find`).
        predictions: the predictions' folder (module docstring).
        images: the images to score (default: the split's list).
        split: ``val`` or ``test`` (the list's name; test scans are not public).
        embedding: ``(face_index, barycentric)`` of a 68-landmark embedding, for
            meshes without landmark files.
        refine: ``similarity`` (NoW), ``rigid`` or ``none``.
        crop_factor: the face crop's radius factor (1.4, NoW's).
        workers: processes.
    """
    layout = NowLayout.find(root)
    pred = Path(predictions)
    if not pred.is_dir():
        raise InputError(f"{pred}: no such predictions folder")
    items = images if images is not None else read_image_list(layout.image_list(split))
    settings = ShapeSettings(crop_factor, refine)
    jobs, missing = [], []
    for item in items:
        scan, pp = layout.scan(item.subject)
        mesh, lmk = find_prediction(pred, item)
        if mesh is None:
            missing.append(item.id)
            continue
        jobs.append(_Job(item, scan, pp, mesh, lmk, embedding, settings))
    rows: list[dict[str, Any]] = []
    failed: list[dict[str, str]] = []
    pooled: dict[str, list[np.ndarray]] = {}
    from tqdm import tqdm

    done = parallel_map(_score_one, jobs, workers)
    # a progress bar on a terminal (stderr): a large prediction mesh takes a while
    for item, dist, row in tqdm(done, total=len(jobs), desc="NoW", unit="image", disable=None):
        if dist is None:
            failed.append({"id": item.id, "reason": str(row["error"])})
            continue
        rows.append(row)
        pooled.setdefault(item.challenge, []).append(dist)
    return _now_result(items, rows, pooled, missing, failed, settings)


def _now_result(
    items: list[NowImage],
    rows: list[dict[str, Any]],
    pooled: dict[str, list[np.ndarray]],
    missing: list[str],
    failed: list[dict[str, str]],
    settings: ShapeSettings,
) -> EvaluationResult:
    def cat(parts: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(0, np.float32)

    groups: dict[str, list[np.ndarray]] = {"all": [d for v in pooled.values() for d in v]}
    for ch, (cond, _view) in NOW_CHALLENGES.items():
        groups[cond] = pooled.get(ch, [])
    groups["multiview"] = [
        d for ch, v in pooled.items() if NOW_CHALLENGES[ch][1] == "multiview" for d in v
    ]
    groups["selfie (single view)"] = pooled.get("selfie", [])
    curves = {k: cat(v) for k, v in groups.items()}

    def table(names: list[str]) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for n in names:
            st = distance_stats(curves[n])
            out[n] = {
                "median_mm": st["median"],
                "mean_mm": st["mean"],
                "std_mm": st["std"],
                "images": len(groups[n]),
                "vertices": int(curves[n].size),
            }
        return out

    conditions = [c for c, _ in NOW_CHALLENGES.values()]
    return EvaluationResult(
        benchmark="now",
        settings={
            "crop_factor": settings.crop_factor,
            "refine": settings.refine,
            "statistics": "pooled over all scan vertices of the images of a row",
        },
        tables={
            "NoW (median / mean / std of the scan-to-mesh distance, mm)": table(["all"]),
            "per condition": table(conditions),
            "per view": table(["multiview", "selfie (single view)"]),
        },
        per_sample=rows,
        counts={
            "images": len(items),
            "scored": len(rows),
            "missing": len(missing),
            "failed": len(failed),
        },
        missing=missing,
        excluded=failed,
        curves={k: curves[k] for k in ["all", *conditions] if curves[k].size},
    )
