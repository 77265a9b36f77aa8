"""One head of ``dad3d predict``'s and ``dad3d fit``'s JSON, written and read in one place.

:class:`HeadRecord` is a head as those files hold it (``docs/inference.md``): ``to_json``
gives the dict (values rounded as written), ``from_json`` reads one back, checking its
``schema_version`` and every field, so that ``to_json(from_json(d)) == d``. Predict's
heads carry ``landmarks_68_3d``, ``rotation_matrix_face``, ``translation``, ``scale`` and
``crop``; fit's carry ``model_view_matrix``, ``projection_matrix`` and the ``fit`` block;
a key whose value is ``None`` is left out, except ``score``, ``landmarks_191`` and
``focal_length``, written ``null``.

Layer 2 (``docs/architecture.md``): ``inference`` and ``fitting`` both write it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputError
from .geometry.crop import CropTransform

__all__ = ["EULER_CONVENTION", "SCHEMA_VERSION", "HeadRecord"]

#: the version of a head's keys and their meaning; a reader refuses any other
SCHEMA_VERSION = 1
EULER_CONVENTION = "dad3d"
_EULER_KEYS = ("yaw", "pitch", "roll")

Box = tuple[float, float, float, float]
#: every key a head may have
_KEYS = frozenset(
    [
        "schema_version",
        "bbox",
        "score",
        "head_box",
        "landmarks_68",
        "landmarks_68_3d",
        "landmarks_191",
        "landmarks_445",
        "rotation_matrix",
        "rotation_matrix_view",
        "rotation_matrix_face",
        "euler_deg",
        "euler_convention",
        "focal_length",
        "translation",
        "scale",
        "crop",
        "model_view_matrix",
        "projection_matrix",
        "params",
        "fit",
    ]
)


@dataclass
class HeadRecord:
    """One head of a predict or fit JSON file (module docstring). Points are ``(N, 2)``
    image pixels, rotations ``(3, 3)`` vision-frame matrices, ``params`` the head-model
    coefficients by name (``jaw``: the jaw joint's axis-angle, 3 numbers)."""

    bbox: Box
    score: float | None
    head_box: Box
    landmarks_68: np.ndarray
    landmarks_191: np.ndarray | None
    rotation_matrix: np.ndarray
    rotation_matrix_view: np.ndarray
    euler_deg: dict[str, float]
    focal_length: float | None
    params: dict[str, list[float]]
    euler_convention: str = EULER_CONVENTION
    landmarks_68_3d: np.ndarray | None = None
    landmarks_445: np.ndarray | None = None
    rotation_matrix_face: np.ndarray | None = None
    translation: list[float] | None = None
    scale: float | None = None
    crop: CropTransform | None = None
    model_view_matrix: np.ndarray | None = None
    projection_matrix: np.ndarray | None = None
    fit: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        """The head's JSON object, its keys in the files' order."""

        def pts(a: np.ndarray | None) -> list[list[float]] | None:
            return None if a is None else np.round(a, 3).tolist()

        def matrix(a: np.ndarray, decimals: int) -> list[list[float]]:
            return np.round(a, decimals).tolist()

        out: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "bbox": [round(float(v), 2) for v in self.bbox],
            "score": None if self.score is None else round(float(self.score), 5),
            "head_box": [round(float(v), 2) for v in self.head_box],
            "landmarks_68": pts(self.landmarks_68),
        }
        if self.landmarks_68_3d is not None:
            out["landmarks_68_3d"] = pts(self.landmarks_68_3d)
        out["landmarks_191"] = pts(self.landmarks_191)
        if self.landmarks_445 is not None:
            out["landmarks_445"] = pts(self.landmarks_445)
        out["rotation_matrix"] = matrix(self.rotation_matrix, 7)
        out["rotation_matrix_view"] = matrix(self.rotation_matrix_view, 7)
        if self.rotation_matrix_face is not None:
            out["rotation_matrix_face"] = matrix(self.rotation_matrix_face, 7)
        out["euler_deg"] = {k: round(float(v), 3) for k, v in self.euler_deg.items()}
        out["euler_convention"] = self.euler_convention
        out["focal_length"] = None if self.focal_length is None else round(self.focal_length, 2)
        if self.translation is not None:
            out["translation"] = [round(float(v), 6) for v in self.translation]
        if self.scale is not None:
            out["scale"] = round(float(self.scale), 6)
        if self.crop is not None:
            out["crop"] = {
                "origin": list(self.crop.origin),
                "scale": self.crop.scale,
                "pad": list(self.crop.pad),
            }
        if self.model_view_matrix is not None:
            out["model_view_matrix"] = matrix(self.model_view_matrix, 9)
        if self.projection_matrix is not None:
            out["projection_matrix"] = matrix(self.projection_matrix, 9)
        out["params"] = {k: [round(float(x), 6) for x in v] for k, v in self.params.items()}
        if self.fit is not None:
            out["fit"] = self.fit
        return out

    @classmethod
    def from_json(cls, obj: Any, source: str = "the head") -> HeadRecord:
        """Read :meth:`to_json`'s object back; ``source`` names it in errors (``a.json:
        head 0``). A missing or other ``schema_version``, a missing key or a value of the
        wrong kind or shape is an :class:`~dad3dheads.errors.InputError` naming the key."""
        r = _Reader(obj, source)
        unknown = sorted(set(r.obj) - _KEYS)
        if unknown:
            raise InputError(f"{source}: unknown keys {unknown} in a schema_version 1 head")
        return cls(
            bbox=r.box("bbox"),
            score=r.number("score", optional=True),
            head_box=r.box("head_box"),
            landmarks_68=r.points("landmarks_68", 68),
            landmarks_191=r.optional_points("landmarks_191", 191, null=True),
            rotation_matrix=r.matrix("rotation_matrix", 3),
            rotation_matrix_view=r.matrix("rotation_matrix_view", 3),
            euler_deg=r.euler("euler_deg"),
            focal_length=r.number("focal_length", optional=True, positive=True),
            params=r.params("params"),
            euler_convention=r.text("euler_convention", EULER_CONVENTION),
            landmarks_68_3d=r.optional_points("landmarks_68_3d", 68),
            landmarks_445=r.optional_points("landmarks_445", 445),
            rotation_matrix_face=r.optional_matrix("rotation_matrix_face", 3),
            translation=r.numbers("translation", 3),
            scale=r.number("scale", absent=True),
            crop=r.crop("crop"),
            model_view_matrix=r.optional_matrix("model_view_matrix", 4),
            projection_matrix=r.optional_matrix("projection_matrix", 4),
            fit=r.block("fit"),
        )


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


class _Reader:
    """Each field of a head's JSON object, checked; every refusal names ``source`` and the
    key, and says what was expected."""

    def __init__(self, obj: Any, source: str) -> None:
        self.source = source
        if not isinstance(obj, Mapping):
            raise InputError(f"{source}: expected a head as a JSON object, got {_kind(obj)}")
        version = obj.get("schema_version")
        if "schema_version" not in obj:
            raise InputError(
                f"{source}: no schema_version (expected {SCHEMA_VERSION}: a head written by "
                "dad3d 0.x before the version was recorded, or not a dad3d head)"
            )
        if version != SCHEMA_VERSION or isinstance(version, bool):
            raise InputError(
                f"{source}: schema_version {version!r}, expected {SCHEMA_VERSION} (this "
                "dad3d reads only that version)"
            )
        self.obj = obj

    def fail(self, key: str, expected: str, got: Any) -> InputError:
        return InputError(f"{self.source}: {key}: expected {expected}, got {_kind(got)}")

    def get(self, key: str, absent: bool) -> Any:
        """The value of ``key``; a missing key is an error unless ``absent`` (then None)."""
        if key not in self.obj:
            if absent:
                return None
            raise InputError(f"{self.source}: no {key!r}")
        return self.obj[key]

    def number(
        self, key: str, *, optional: bool = False, absent: bool = False, positive: bool = False
    ) -> float | None:
        v = self.get(key, absent)
        if v is None and (optional or absent):
            return None
        if not _is_number(v) or (positive and v <= 0):
            kind = "a positive number" if positive else "a finite number"
            raise self.fail(key, kind + (" or null" if optional else ""), v)
        return float(v)

    def numbers(self, key: str, n: int, absent: bool = True) -> list[float] | None:
        v = self.get(key, absent)
        if v is None and absent:
            return None
        if not isinstance(v, list) or len(v) != n or not all(_is_number(x) for x in v):
            raise self.fail(key, f"{n} finite numbers", v)
        return [float(x) for x in v]

    def box(self, key: str) -> Box:
        v = self.numbers(key, 4, absent=False)
        assert v is not None
        if v[2] < 0 or v[3] < 0:
            raise InputError(f"{self.source}: {key}: expected [x, y, w, h] with w, h >= 0")
        return (v[0], v[1], v[2], v[3])

    def array(self, key: str, v: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(key, what, v) from None
        if a.shape != shape or not np.isfinite(a).all() or _has_bool(v):
            raise self.fail(key, what, v)
        return a

    def points(self, key: str, n: int) -> np.ndarray:
        return self.array(key, self.get(key, False), (n, 2), f"{n} [x, y] points")

    def optional_points(self, key: str, n: int, *, null: bool = False) -> np.ndarray | None:
        """``null``: the key must be there and may be ``null``; otherwise it may be left out."""
        v = self.get(key, absent=not null)
        if v is None:
            return None
        return self.array(key, v, (n, 2), f"{n} [x, y] points" + (" or null" if null else ""))

    def matrix(self, key: str, n: int) -> np.ndarray:
        return self.array(key, self.get(key, False), (n, n), f"a {n} x {n} matrix of numbers")

    def optional_matrix(self, key: str, n: int) -> np.ndarray | None:
        v = self.get(key, True)
        return None if v is None else self.array(key, v, (n, n), f"a {n} x {n} matrix of numbers")

    def euler(self, key: str) -> dict[str, float]:
        v = self.get(key, False)
        if not isinstance(v, Mapping) or sorted(v) != sorted(_EULER_KEYS):
            raise self.fail(key, "an object of yaw, pitch and roll", v)
        if not all(_is_number(v[k]) for k in _EULER_KEYS):
            raise self.fail(key, "yaw, pitch and roll as finite numbers", v)
        return {k: float(v[k]) for k in v}

    def text(self, key: str, expected: str) -> str:
        v = self.get(key, False)
        if v != expected:
            raise InputError(f"{self.source}: {key}: expected {expected!r}, got {v!r}")
        return expected

    def params(self, key: str) -> dict[str, list[float]]:
        v = self.get(key, False)
        if not isinstance(v, Mapping) or not all(isinstance(k, str) for k in v):
            raise self.fail(key, "an object of coefficient lists", v)
        for name, values in v.items():
            if not isinstance(values, list) or not all(_is_number(x) for x in values):
                raise self.fail(f"{key}.{name}", "a list of finite numbers", values)
        return {name: [float(x) for x in values] for name, values in v.items()}

    def crop(self, key: str) -> CropTransform | None:
        v = self.get(key, True)
        if v is None:
            return None
        what = "an object of origin [x, y], scale > 0 and pad [x, y]"
        if not isinstance(v, Mapping) or sorted(v) != ["origin", "pad", "scale"]:
            raise self.fail(key, what, v)
        parts = [v["origin"], v["pad"]]
        if not all(isinstance(p, list) and len(p) == 2 and all(map(_is_number, p)) for p in parts):
            raise self.fail(key, what, v)
        if not _is_number(v["scale"]) or v["scale"] <= 0:
            raise self.fail(key, what, v)
        (ox, oy), (px, py) = v["origin"], v["pad"]
        return CropTransform(
            origin=(float(ox), float(oy)), scale=float(v["scale"]), pad=(float(px), float(py))
        )

    def block(self, key: str) -> dict[str, Any] | None:
        v = self.get(key, True)
        if v is not None and not isinstance(v, dict):
            raise self.fail(key, "an object", v)
        return v


def _has_bool(v: Any) -> bool:
    """Whether a nested list holds a ``true`` / ``false`` (numpy would read it as 1 / 0)."""
    if isinstance(v, bool):
        return True
    return isinstance(v, list) and any(_has_bool(x) for x in v)


def _kind(v: Any) -> str:
    """A short description of a JSON value for an error message."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return repr(v) if len(v) <= 40 else f"a string of {len(v)} characters"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, Mapping):
        keys = ", ".join(sorted(map(str, v))[:6])
        return f"an object ({keys})" if keys else "an empty object"
    return type(v).__name__
