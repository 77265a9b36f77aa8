"""Annotation quality ``F_Q``: how well several labellers of the same photos agree.

For an image ``n`` labelled by ``m >= 2`` annotators, each labelling ``L_a`` is 68
points ``(68, 2)`` (pixels). With ``d(a, b)`` the mean over the 68 points of the
Euclidean distance between ``L_a`` and ``L_b``::

    F_Q(n) = (1 / d_n) * mean over the m (m - 1) / 2 pairs {a, b} of d(a, b)
    F_Q    = mean over the images with m >= 2 of F_Q(n)

``d_n = sqrt(w h)``, ``w`` and ``h`` the width and height of the box of the **mean
labelling**'s 68 points (the per-point mean over the annotators), so ``F_Q`` is
scale-free like the benchmark's NME (``docs/conventions.md`` §10); lower is better.
A point one labelling lacks (``NaN``, a point not placed in the 68-point mode) is
left out of that pair's mean and of the mean labelling; a pair sharing no point is
left out of the image's mean. The image's **best sample** is the annotator whose
labels lie closest to the others' (the smallest mean of ``d(a, b)`` over the
others ``b``): the labelling to keep when one per image is wanted. When two or more
annotators are equally close (always so with two: each is ``d(a, b)`` from the
other) it is undecided (``None``), not the first name.

:func:`project_quality` gathers a project's labels: each track is one labeller,
the pin mode's labels are the fit's 68 landmarks and the 68-point mode's the
placed points, reported apart so the two schemes can be compared (the paper's
table of annotation schemes). Images are named by their original file name (the
content-hashed name after it when two share one). A labelling that never moved from
the pre-annotation (every pin a suggested pin on its suggested pixel, or every
placed point on a suggested landmark, within :data:`UNMOVED_PX`) is flagged
(``unmoved``): two of them agree perfectly, and ``F_Q`` reads that as quality.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = [
    "UNMOVED_PX",
    "ImageQuality",
    "QualityReport",
    "annotation_quality",
    "image_names",
    "project_quality",
]

#: the annotation modes whose labels :func:`project_quality` compares
MODES = ("pins", "points68")
#: a labelling within this many pixels of the suggestion everywhere never moved from it
UNMOVED_PX = 0.5
#: closeness values this near (relative) are a tie for the best sample
_TIE = 1e-9


@dataclass
class ImageQuality:
    """One image's agreement.

    Attributes:
        value: ``F_Q(n)`` (module docstring).
        best: the annotator closest to the others, ``None`` when undecided (a tie: two
            labellers always are).
        annotators: those who labelled it (sorted).
        pair_px: the mean pair distance in pixels (before dividing by ``d_n``).
        d_n: the mean labelling's box size ``sqrt(w h)``, pixels.
    """

    value: float
    best: str | None
    annotators: list[str]
    pair_px: float
    d_n: float
    #: the annotators whose labelling never moved from the suggestion (module docstring)
    unmoved: list[str] = field(default_factory=list)
    #: the image's content-hashed file in the project, when known
    file: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "best": self.best,
            "best_undecided": self.best is None,
            "annotators": self.annotators,
            "pair_px": self.pair_px,
            "d_n": self.d_n,
            "unmoved": self.unmoved,
            "file": self.file,
        }


@dataclass
class QualityReport:
    """``F_Q`` over a label set: ``fq`` is ``None`` when no image has two labellings."""

    fq: float | None
    images: dict[str, ImageQuality] = field(default_factory=dict)
    #: images with fewer than two usable labellings (not in ``fq``)
    single: int = 0
    #: images with two or more labellings that cannot be compared: their points share no
    #: point or span no area (not in ``fq``)
    degenerate: int = 0

    def why_none(self) -> str:
        """Why ``fq`` is ``None``, in words."""
        if self.degenerate:
            return (
                f"{self.degenerate} image(s) labelled in >= 2 tracks, but their labellings "
                "share no point or span no area"
            )
        return "no image in >= 2 tracks"

    @property
    def num_images(self) -> int:
        return len(self.images)

    def to_json(self) -> dict[str, Any]:
        return {
            "fq": self.fq,
            "num_images": self.num_images,
            "single_labelled_images": self.single,
            "degenerate_images": self.degenerate,
            "unmoved_labellings": self.num_unmoved,
            "images": {k: v.to_json() for k, v in self.images.items()},
        }

    @property
    def num_unmoved(self) -> int:
        """Labellings (of the images compared) that never moved from the suggestion."""
        return sum(len(q.unmoved) for q in self.images.values())


def _pair_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance over the points both labellings have (NaN when none)."""
    d = np.linalg.norm(a - b, axis=1)
    d = d[np.isfinite(d)]
    return float(d.mean()) if d.size else float("nan")


def _image_quality(labels: Mapping[str, np.ndarray]) -> ImageQuality | None:
    names = sorted(labels)
    pts = {k: np.asarray(labels[k], np.float64).reshape(68, 2) for k in names}
    names = [k for k in names if np.isfinite(pts[k]).all(1).any()]
    if len(names) < 2:
        return None
    stack = np.stack([pts[k] for k in names])  # (m, 68, 2)
    with warnings.catch_warnings():  # a point no labelling has: NaN, left out below
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(stack, axis=0)
    mean = mean[np.isfinite(mean).all(1)]
    w, h = mean.max(0) - mean.min(0)
    d_n = float(np.sqrt(w * h))
    pair = {(a, b): _pair_distance(pts[a], pts[b]) for a, b in combinations(names, 2)}
    usable = [v for v in pair.values() if np.isfinite(v)]
    if not usable or not d_n > 0:
        return None
    pair_px = float(np.mean(usable))

    def closeness(a: str) -> float:
        ds = [v for (p, q), v in pair.items() if a in (p, q) and np.isfinite(v)]
        return float(np.mean(ds)) if ds else float("inf")

    close = {a: closeness(a) for a in names}
    low = min(close.values())
    nearest = [a for a in names if close[a] <= low + _TIE * max(low, 1.0)]
    best = nearest[0] if len(nearest) == 1 else None
    return ImageQuality(pair_px / d_n, best, names, pair_px, d_n)


def annotation_quality(labels: Mapping[str, Mapping[str, np.ndarray]]) -> QualityReport:
    """``F_Q`` (module docstring) of ``labels``: ``{image: {annotator: (68, 2) points}}``.

    Images with fewer than two usable labellings are counted in ``single`` and left
    out of ``fq``.
    """
    report = QualityReport(fq=None)
    for image in sorted(labels):
        q = _image_quality(labels[image])
        if q is not None:
            report.images[image] = q
            continue
        usable = [
            k
            for k, v in labels[image].items()
            if np.isfinite(np.asarray(v, np.float64).reshape(68, 2)).all(1).any()
        ]
        if len(usable) >= 2:
            report.degenerate += 1
        else:
            report.single += 1
    if report.images:
        report.fq = float(np.mean([q.value for q in report.images.values()]))
    return report


def _labels_of(state: dict[str, Any], mode: str) -> np.ndarray | None:
    """A stored annotation's 68 points in ``mode``, or None if it has none there."""
    if state.get("mode") != mode:
        return None
    if mode == "pins":
        fit = state.get("fit")
        if not fit or not state.get("pins"):
            return None
        return np.asarray(fit["landmarks_68"], np.float64)
    points = state.get("points_68")
    if not points or all(p is None for p in points):
        return None
    return np.array([[np.nan, np.nan] if p is None else p for p in points], np.float64)


def _unmoved(state: dict[str, Any], mode: str, suggestion: dict[str, Any] | None) -> bool:
    """Whether a labelling never moved from the suggestion (module docstring)."""
    if not suggestion or not suggestion.get("pins"):
        return False
    from .head import on_the_prior

    if mode == "pins":
        pins = state.get("pins") or []
        spots: dict[tuple[int, tuple[float, ...]], list[tuple[float, float]]] = {}
        for raw, moved in zip(suggestion["pins"], on_the_prior(suggestion)["pins"], strict=True):
            key = (int(raw["face"]), tuple(round(float(b), 6) for b in raw["bary"]))
            spots.setdefault(key, []).extend([(raw["x"], raw["y"]), (moved["x"], moved["y"])])
        for p in pins:
            if "face" not in p:
                return False
            at = spots.get((int(p["face"]), tuple(round(float(b), 6) for b in p["bary"])), [])
            if not any(math.hypot(p["x"] - x, p["y"] - y) <= UNMOVED_PX for x, y in at):
                return False
        return bool(pins)
    points = state.get("points_68") or []
    refs = [
        np.asarray(r, np.float64)
        for r in (suggestion.get("landmarks_68"), (suggestion.get("fit") or {}).get("landmarks_68"))
        if r is not None
    ]
    placed = [(i, p) for i, p in enumerate(points) if p is not None]
    return bool(placed) and all(
        any(math.hypot(p[0] - r[i][0], p[1] - r[i][1]) <= UNMOVED_PX for r in refs)
        for i, p in placed
    )


def image_names(rows: Iterable[Any]) -> dict[int, str]:
    """``{image id: name}``: its original file name, the content-hashed name after it
    (``a.jpg (2418889d0d83962d.jpg)``) when two images share one."""
    rows = list(rows)
    count: dict[str, int] = {}
    for row in rows:
        count[row.original_name] = count.get(row.original_name, 0) + 1
    return {
        row.id: row.original_name
        if count[row.original_name] == 1
        else f"{row.original_name} ({row.file})"
        for row in rows
    }


def _checked_tracks(project: Any, tracks: Iterable[str] | None) -> list[str]:
    known = project.store.tracks()
    names = list(tracks) if tracks is not None else known
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise InputError(
            f"{project.root}: no track named {', '.join(map(repr, unknown))}; its tracks: "
            f"{', '.join(known) or 'none yet'}"
        )
    return names


def _reports(
    store: Any,
    names: list[str],
    rows: list[Any],
    only_done: bool,
) -> dict[str, QualityReport]:
    label_of = image_names(store.images())
    wanted = {row.id for row in rows}
    heads = {track: store.heads(track) for track in names}
    suggestions: dict[int, dict[str, Any] | None] = {}
    out = {}
    for mode in MODES:
        labels: dict[str, dict[str, np.ndarray]] = {}
        unmoved: dict[str, list[str]] = {}
        for track in names:
            for image_id, (_, state) in heads[track].items():
                if image_id not in wanted:
                    continue
                if only_done and state.get("status") != "done":
                    continue
                pts = _labels_of(state, mode)
                if pts is None:
                    continue
                name = label_of[image_id]
                labels.setdefault(name, {})[track] = pts
                if image_id not in suggestions:
                    suggestions[image_id] = store.suggestion(image_id)
                if _unmoved(state, mode, suggestions[image_id]):
                    unmoved.setdefault(name, []).append(track)
        report = annotation_quality(labels)
        files = {label_of[row.id]: row.file for row in rows}
        for name, q in report.images.items():
            q.unmoved = sorted(t for t in unmoved.get(name, []) if t in q.annotators)
            q.file = files.get(name)
        out[mode] = report
    return out


def project_quality(
    project: Any, tracks: Iterable[str] | None = None, only_done: bool = False
) -> dict[str, QualityReport]:
    """``{mode: F_Q report}`` of a project's labels (module docstring): each track one
    labeller (``tracks``: those to compare, default every track), keyed by image name
    (:func:`image_names`).

    Args:
        project: an opened :class:`~dad3dheads.annotate.project.Project`.
        only_done: count only annotations whose status is ``done``.
    """
    names = _checked_tracks(project, tracks)
    return _reports(project.store, names, project.store.images(), only_done)


def image_quality(
    project: Any, image_id: int, tracks: Iterable[str] | None = None
) -> dict[str, Any]:
    """One image's agreement per mode (``GET /api/images/{id}/quality``): ``{"image",
    "tracks", "modes": {mode: ImageQuality JSON | None}}`` (``None``: fewer than two
    labellings to compare in that mode)."""
    row = project.store.image(image_id)
    names = _checked_tracks(project, tracks)
    reports = _reports(project.store, names, [row], only_done=False)
    modes: dict[str, Any] = {}
    for mode, r in reports.items():
        (q,) = r.images.values() if r.images else (None,)
        modes[mode] = None if q is None else {"fq": q.value, **q.to_json()}
    return {"image": image_id, "tracks": names, "modes": modes}
