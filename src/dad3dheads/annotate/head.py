"""The project's head model, its fitter, and the fit as the tool stores and serves it.

:class:`HeadContext` is built once per server (the fitter takes a few tenths of
a second to build) and shared by every request: the fitter and the head-model
layer only read their arrays, so concurrent requests may use them.

The **fit object** (``docs/annotate.md``) holds what the front end draws and
what export needs: the 68 landmarks, the benchmark's ``rotation_matrix``, the
anchor's ``translation`` (vision frame, metres), the dataset's
``model_view_matrix`` and ``projection_matrix``, ``focal_length``, the
residuals and the coefficients (``params``). :meth:`HeadContext.head_fit`
rebuilds the :class:`~dad3dheads.fitting.HeadFit` from it (warm starts, export).
"""

from __future__ import annotations

from functools import cached_property, lru_cache
from typing import Any

import numpy as np

from ..errors import InputError
from ..fitting import FitResult, HeadFit, HeadFitter, Pin, pins_from_json
from ..headmodel import HeadAssets, HeadModelData, assets_from_model, load_head_model
from ..headmodel.errors import HeadModelFileError
from .names import LANDMARK_NAMES_68, PointNames
from .visibility import face_orientation, visible_vertices

__all__ = [
    "MESH_LAYOUT",
    "HeadContext",
    "load_head",
    "mesh_bytes",
    "mesh_json",
    "on_the_prior",
    "shared_head",
]


def load_head(spec: str) -> tuple[HeadModelData, HeadAssets]:
    """A head model by name (``open``, ``flame:PATH``, ``npz:PATH``...) and its topology:
    the assets it carries, or, for FLAME, the authors' index files (``DAD3D_ASSETS``)."""
    data = load_head_model(spec)
    try:
        assets = assets_from_model(data)
    except HeadModelFileError:
        assets = HeadAssets.from_directory(None)
        assets.check_model(data.num_vertices, data.name)
    return data, assets


def _rounded(a: np.ndarray, digits: int) -> list[Any]:
    return np.round(np.asarray(a, np.float64), digits).tolist()


class HeadContext:
    """A head model's fitter and the conversions between fits and JSON (module docstring).

    Args:
        spec: the head model's name as :func:`load_head` takes it.
    """

    def __init__(self, spec: str) -> None:
        self.spec = spec
        self.data, self.assets = load_head(spec)
        self.fitter = HeadFitter(self.data, self.assets)
        self.faces = np.asarray(self.assets.faces, np.int64)
        self.orientation = face_orientation(np.asarray(self.data.v_template), self.faces)
        head = self.assets.vertex_sets.get("head")
        #: the vertices whose projected extent is the dataset's head bbox (as synth does)
        self.bbox_vertices = np.arange(self.data.num_vertices) if head is None else head

    @property
    def num_vertices(self) -> int:
        return int(self.data.num_vertices)

    @property
    def num_faces(self) -> int:
        return int(self.faces.shape[0])

    # ------------------------------------------------------------------ inputs
    def pins(self, items: Any, source: str = "pins") -> list[Pin]:
        """Validated pins (:func:`~dad3dheads.fitting.pins_from_json`)."""
        return pins_from_json(
            items, num_vertices=self.num_vertices, num_faces=self.num_faces, source=source
        )

    def head_fit(self, obj: dict[str, Any], width: int, height: int, source: str) -> HeadFit:
        """The :class:`HeadFit` of a stored fit object."""
        params = obj.get("params") or {}
        d = {
            "width": width,
            "height": height,
            "rotation": obj.get("rotation_matrix"),
            "translation": obj.get("translation"),
            "focal": obj.get("focal_length"),
            "shape": params.get("shape", []),
            "expression": params.get("expression", []),
            "jaw": params.get("jaw", 0.0),
        }
        return HeadFit.from_json(d, self.data.num_shape, self.data.num_expression, source)

    # ------------------------------------------------------------------ outputs
    def fit_object(self, fit: HeadFit, result: FitResult | None = None) -> dict[str, Any]:
        """The fit object of ``fit`` (with ``result``'s residuals when given)."""
        mesh = self.fitter.mesh(fit)
        residuals = np.zeros(0) if result is None else result.residuals_px
        return {
            "landmarks_68": _rounded(self.fitter.landmarks_68(fit, mesh), 4),
            "rotation_matrix": np.asarray(fit.rotation).tolist(),
            "translation": np.asarray(fit.translation).tolist(),
            "rms_px": 0.0 if result is None else round(float(result.rms_px), 5),
            "residuals_px": _rounded(residuals, 4),
            "model_view_matrix": fit.model_view().tolist(),
            "projection_matrix": fit.projection().tolist(),
            "focal_length": float(fit.focal),
            "stage": "none" if result is None else result.stage,
            "params": {
                "shape": np.asarray(fit.shape).tolist(),
                "expression": np.asarray(fit.expression).tolist(),
                "jaw": float(fit.jaw),
            },
        }

    def mesh_arrays(self, fit: HeadFit) -> dict[str, np.ndarray]:
        """The fitted mesh for the review views: ``vertices_px`` ``(V, 3)`` (x, y pixels,
        depth metres), ``vertices_camera`` ``(V, 3)`` (vision frame, metres) and
        ``visible`` ``(V,)`` bool (:mod:`.visibility`)."""
        X = self.fitter.camera_vertices(fit)
        z = X[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            px = fit.focal * X[:, :2] / z[:, None] + np.asarray(fit.principal)
        px = np.where(np.isfinite(px), px, 0.0)
        vis = visible_vertices(X, self.faces, fit.focal, fit.principal, self.orientation)
        return {
            "vertices_px": np.column_stack([px, z]),
            "vertices_camera": np.asarray(X, np.float64),
            "visible": np.asarray(vis, bool),
        }

    def mesh(self, fit: HeadFit) -> dict[str, Any]:
        """:meth:`mesh_arrays` as JSON lists (pixels to 1/1000, metres to 1/1000 mm,
        ``visible`` 0/1)."""
        return mesh_json(self.mesh_arrays(fit))

    def bbox(
        self, fit: HeadFit, mesh: np.ndarray | None = None
    ) -> tuple[float, float, float, float]:
        """The head box ``(x, y, w, h)``: the head vertices' projected extent clamped to
        the image, as ``dad3d synth`` writes it."""
        v = self.fitter.mesh(fit) if mesh is None else mesh
        px, _ = fit.project(v[self.bbox_vertices])
        x0, y0 = np.clip(px.min(0), 0, [fit.width, fit.height])
        x1, y1 = np.clip(px.max(0), 0, [fit.width, fit.height])
        return (float(x0), float(y0), float(x1 - x0), float(y1 - y0))

    @cached_property
    def names(self) -> PointNames:
        """Each vertex's and landmark's name (:mod:`.names`)."""
        regions = {**self.assets.regions_191, **self.assets.regions_445}
        return PointNames(
            np.asarray(self.data.v_template, np.float64),
            np.asarray(self.assets.landmarks_68.face_index),
            np.asarray(self.assets.landmarks_68.barycentric),
            self.faces,
            regions,
            self.assets.vertex_sets,
        )

    @cached_property
    def topology(self) -> dict[str, Any]:
        """``faces``, the 68-landmark embedding and the 191 keypoint vertices, the
        landmarks' names and every vertex's."""
        kp = self.assets.keypoints_191
        return {
            "num_vertices": self.num_vertices,
            "faces": self.faces.tolist(),
            "landmarks_68": {
                "face": np.asarray(self.assets.landmarks_68.face_index).tolist(),
                "bary": _rounded(self.assets.landmarks_68.barycentric, 7),
            },
            "keypoints_191": None if kp is None else np.asarray(kp).tolist(),
            "vertex_sets": {k: np.asarray(v).tolist() for k, v in self.assets.vertex_sets.items()},
            "landmark_names_68": list(LANDMARK_NAMES_68),
            "vertex_names": self.names.to_json(),
        }

    # ------------------------------------------------------------------ pre-annotation
    def suggestion(
        self, width: int, height: int, landmarks: np.ndarray | None, **info: Any
    ) -> dict[str, Any]:
        """The stored pre-annotation of one image: ``landmarks_68`` (the model's, or
        ``None`` with no face found), the prior ``fit`` (the head fitted to those landmarks,
        or the frontal start pose without them) and the suggested ``pins`` (each landmark's
        point of the mesh, ``{face, bary}``, on the prior fit's pixel for it: accepting a
        suggestion leaves the head where the prior put it)."""
        if landmarks is None:
            return {
                "landmarks_68": None,
                "pins": [],
                "fit": self.fit_object(self.fitter.initial(width, height)),
                **info,
            }
        lm = np.asarray(landmarks, np.float64)
        if lm.shape != (68, 2) or not np.isfinite(lm).all():
            raise InputError(f"expected (68, 2) finite landmarks, got {lm.shape}")
        result = self.fitter.fit(width, height, landmarks=lm)
        fit = self.fit_object(result.fit, result)
        emb = self.assets.landmarks_68
        pins = [
            {"face": int(f), "bary": [float(b) for b in bary], "x": 0.0, "y": 0.0}
            for f, bary in zip(emb.face_index, emb.barycentric, strict=True)
        ]
        out = {"landmarks_68": _rounded(lm, 3), "pins": pins, "fit": fit, **info}
        return on_the_prior(out)

    def prior(self, suggestion: dict[str, Any] | None, width: int, height: int) -> HeadFit:
        """The pose the re-fits pull toward: the suggestion's fit, else the start pose."""
        if suggestion and suggestion.get("fit"):
            return self.head_fit(suggestion["fit"], width, height, "the stored suggestion")
        return self.fitter.initial(width, height)


def mesh_json(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """:meth:`HeadContext.mesh_arrays` as JSON lists."""
    return {
        "vertices_px": np.round(arrays["vertices_px"], 3).tolist(),
        "vertices_camera": np.round(arrays["vertices_camera"], 6).tolist(),
        "visible": arrays["visible"].astype(int).tolist(),
    }


#: the binary mesh's layout (``GET /api/images/{id}/mesh?format=binary``), in order
MESH_LAYOUT = "vertices_px <f4[V,3]; vertices_camera <f4[V,3]; visible u1[V]"


def mesh_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """:meth:`HeadContext.mesh_arrays` as bytes (:data:`MESH_LAYOUT`: little-endian
    float32 rows of ``x, y, depth`` pixels then of camera-frame metres, then one byte
    0/1 per vertex)."""
    return b"".join(
        [
            np.ascontiguousarray(arrays["vertices_px"], "<f4").tobytes(),
            np.ascontiguousarray(arrays["vertices_camera"], "<f4").tobytes(),
            np.ascontiguousarray(arrays["visible"], np.uint8).tobytes(),
        ]
    )


def on_the_prior(suggestion: dict[str, Any]) -> dict[str, Any]:
    """The suggestion with its pins on the prior fit's pixels for their landmarks (the
    fit's ``landmarks_68``, rounded to 1/1000 px), as :meth:`HeadContext.suggestion` makes
    them; a suggestion stored before (its pins on the network's pixels) is moved there when
    read, so that accepting a pin never moves the head away from the prior."""
    fit = suggestion.get("fit") or {}
    lm = fit.get("landmarks_68")
    pins = suggestion.get("pins") or []
    if lm is None or len(pins) != len(lm):
        return suggestion
    moved = [
        {**p, "x": round(float(q[0]), 3), "y": round(float(q[1]), 3)}
        for p, q in zip(pins, lm, strict=True)
    ]
    return {**suggestion, "pins": moved}


@lru_cache(maxsize=4)
def shared_head(spec: str) -> HeadContext:
    """One :class:`HeadContext` per head model and process: building the fitter takes a
    few tenths of a second, and every server, export and test of the process reuses it."""
    return HeadContext(spec)
