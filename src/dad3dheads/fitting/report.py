"""A fit as ``dad3d predict`` reports a head, plus what only a fit has.

:func:`fit_head_json` gives one head in the keys of ``dad3d predict``'s JSON
(``docs/inference.md``) where they mean the same thing (``landmarks_68``,
``landmarks_191``, ``rotation_matrix``, ``rotation_matrix_view``, ``euler_deg``,
``focal_length``, ``params``, ``bbox``, ``head_box``), plus the dataset's
``model_view_matrix`` and ``projection_matrix`` and a ``fit`` block: its RMS,
the per-pin and per-landmark residuals, the stage and the coefficients freed. Both are
written by :class:`~dad3dheads.headjson.HeadRecord` (``params.jaw`` the jaw joint's
axis-angle, as predict's: the fit's opening angle about x, then two zeros).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..geometry.euler import matrix_to_euler
from ..geometry.projection import MESH_OFFSET
from ..geometry.view import to_view_frame
from ..headjson import EULER_CONVENTION, HeadRecord
from .fitter import FitResult, HeadFitter
from .pins import Pin

__all__ = ["FittedHead", "fit_head_json", "fitted_head"]


@dataclass
class FittedHead:
    """What drawing and writing a fit need, in image pixels.

    ``vertices``: ``(V, 3)`` x, y pixels and depth (m); ``mesh_vertices``: ``(V, 3)``
    the posed mesh in the graphics camera frame (the OBJ); ``landmarks_68``;
    ``landmarks_191`` / ``landmarks_445`` (``None`` without the sets); ``bbox``:
    the 68 landmarks' box ``[x, y, w, h]``; ``head_box``: the projected mesh's box.
    """

    vertices: np.ndarray
    mesh_vertices: np.ndarray
    landmarks_68: np.ndarray
    landmarks_191: np.ndarray | None
    landmarks_445: np.ndarray | None
    bbox: tuple[float, float, float, float]
    head_box: tuple[float, float, float, float]
    rotation_matrix: np.ndarray


def _box(points: np.ndarray) -> tuple[float, float, float, float]:
    lo, hi = points.min(0), points.max(0)
    return (float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1]))


def fitted_head(fitter: HeadFitter, result: FitResult) -> FittedHead:
    """The fitted mesh and its landmark sets in image pixels."""
    fit = result.fit
    mesh = fitter.mesh(fit)
    pix, depth = fit.project(mesh)
    a = fitter.assets
    sets = {
        k: None if idx is None else pix[np.asarray(idx)]
        for k, idx in (("191", a.keypoints_191), ("445", a.keypoints_445))
    }
    lm = fitter.landmarks_68(fit, mesh)
    return FittedHead(
        vertices=np.concatenate([pix, depth[:, None]], axis=1),
        mesh_vertices=fitter.graphics_vertices(fit, mesh),
        landmarks_68=lm,
        landmarks_191=sets["191"],
        landmarks_445=sets["445"],
        bbox=_box(lm),
        head_box=_box(pix),
        rotation_matrix=fit.rotation,
    )


def fit_head_json(
    fitter: HeadFitter,
    result: FitResult,
    head: FittedHead,
    pins: Sequence[Pin] = (),
) -> dict[str, Any]:
    """One head of ``dad3d fit``'s JSON (module docstring)."""
    fit = result.fit
    R = torch.as_tensor(fit.rotation)[None]
    anchor = torch.as_tensor(fit.project(-np.asarray([MESH_OFFSET]))[0])
    R_view = to_view_frame(R, anchor, torch.tensor([fit.intrinsics], dtype=torch.float64))[0]
    euler = np.rad2deg(matrix_to_euler(R, EULER_CONVENTION)[0].numpy())
    n_pins = len(pins)
    res = result.residuals_px
    record = HeadRecord(
        bbox=head.bbox,
        score=None,
        head_box=head.head_box,
        landmarks_68=head.landmarks_68,
        landmarks_191=head.landmarks_191,
        landmarks_445=head.landmarks_445,
        rotation_matrix=fit.rotation,
        rotation_matrix_view=R_view.numpy(),
        euler_deg={k: float(v) for k, v in zip(("yaw", "pitch", "roll"), euler, strict=True)},
        focal_length=float(fit.focal),
        model_view_matrix=fit.model_view(),
        projection_matrix=fit.projection(),
        params={
            "shape": np.asarray(fit.shape, np.float64).tolist(),
            "expression": np.asarray(fit.expression, np.float64).tolist(),
            # the jaw joint's axis-angle, as predict writes it: the fit opens it about x
            "jaw": [float(fit.jaw), 0.0, 0.0],
        },
        fit={
            "rms_px": round(float(result.rms_px), 4),
            "pins": [
                {**p.to_json(), "residual_px": round(float(r), 4)}
                for p, r in zip(pins, res[:n_pins], strict=True)
            ],
            "landmark_residuals_px": np.round(res[n_pins:], 4).tolist(),
            "stage": result.stage,
            "iterations": result.iterations,
            "num_shape": result.num_shape,
            "num_expression": result.num_expression,
            "head_model": fitter.name,
        },
    )
    return record.to_json()
