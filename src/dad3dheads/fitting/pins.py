"""Pins: a point of the head mesh placed on a pixel, the annotation tool's unit of work.

A pin is ``{"vertex": i, "x": px, "y": px}`` (a mesh vertex) or
``{"face": f, "bary": [a, b, c], "x": px, "y": px}`` (a point inside a
triangle, barycentric weights summing to 1), with an optional ``"weight"``
(default 1; 0 keeps the pin but ignores it). Pixels are continuous image
coordinates, x right, y down, origin at the top-left corner
(``docs/conventions.md`` §5).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["Pin", "pin_corners", "pins_from_json", "pins_to_json"]


@dataclass(frozen=True)
class Pin:
    """One pin (module docstring); exactly one of ``vertex`` and ``face`` is set."""

    x: float
    y: float
    vertex: int | None = None
    face: int | None = None
    bary: tuple[float, float, float] | None = None
    weight: float = 1.0

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = (
            {"vertex": self.vertex}
            if self.vertex is not None
            else {"face": self.face, "bary": list(self.bary or ())}
        )
        out.update(x=self.x, y=self.y)
        if self.weight != 1.0:
            out["weight"] = self.weight
        return out


#: the most pins one fit takes, the largest pin weight, and how far outside the image a
#: pin may lie (in image sizes: a pin 10 images away is a typo, not a target)
MAX_PINS = 1000
MAX_PIN_WEIGHT = 1000.0
PIN_RANGE = 10.0


def _number(item: dict, key: str, where: str) -> float:
    v = item.get(key)
    ok = not isinstance(v, bool) and isinstance(v, int | float)
    try:
        value = float(v) if ok else math.nan  # type: ignore[arg-type]
    except OverflowError:  # an integer of hundreds of digits
        value = math.nan
    if not math.isfinite(value):
        shown = repr(v) if len(repr(v)) <= 40 else f"{repr(v)[:37]}..."
        raise InputError(f"{where}: {key!r} must be a finite number, got {shown}")
    return value


def _index(item: dict, key: str, n: int, where: str) -> int:
    v = item[key]
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < n:
        raise InputError(f"{where}: {key!r} must be an integer in [0, {n}), got {v!r}")
    return int(v)


def _one_pin(item: Any, num_vertices: int, num_faces: int, where: str) -> Pin:
    if not isinstance(item, dict):
        raise InputError(f"{where}: a pin must be an object, got {type(item).__name__}")
    unknown = set(item) - {"vertex", "face", "bary", "x", "y", "weight"}
    if unknown:
        raise InputError(f"{where}: unknown key(s) {sorted(unknown)}")
    x, y = _number(item, "x", where), _number(item, "y", where)
    weight = _number(item, "weight", where) if "weight" in item else 1.0
    if weight < 0:
        raise InputError(f"{where}: 'weight' must be >= 0, got {weight}")
    if ("vertex" in item) == ("face" in item):
        raise InputError(f"{where}: a pin needs exactly one of 'vertex' and 'face'")
    if "vertex" in item:
        if "bary" in item:
            raise InputError(f"{where}: 'bary' goes with 'face', not 'vertex'")
        return Pin(x, y, vertex=_index(item, "vertex", num_vertices, where), weight=weight)
    face = _index(item, "face", num_faces, where)
    bary = item.get("bary")
    ok = isinstance(bary, list | tuple) and len(bary) == 3
    b = np.asarray(bary if ok else [], dtype=object)
    if not ok or not all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in b
    ):
        raise InputError(f"{where}: 'bary' must be three finite numbers, got {bary!r}")
    w = np.asarray(b, np.float64)
    if (w < -1e-6).any() or abs(w.sum() - 1.0) > 1e-4:
        raise InputError(f"{where}: 'bary' must be >= 0 and sum to 1, got {bary!r}")
    w = np.clip(w, 0.0, None)
    w = w / w.sum()
    return Pin(x, y, face=face, bary=(float(w[0]), float(w[1]), float(w[2])), weight=weight)


def pins_from_json(
    items: Any,
    *,
    num_vertices: int,
    num_faces: int,
    source: str = "pins",
    image_size: tuple[int, int] | None = None,
) -> list[Pin]:
    """Validate a JSON list of pins (or ``{"pins": [...]}``); errors name ``source`` and the
    pin's position. At most :data:`MAX_PINS` pins, weights at most :data:`MAX_PIN_WEIGHT`,
    and with ``image_size`` ``(W, H)`` every pin within :data:`PIN_RANGE` image sizes of
    the image."""
    if isinstance(items, dict) and "pins" in items:
        items = items["pins"]
    if not isinstance(items, list):
        raise InputError(f"{source}: expected a list of pins, got {type(items).__name__}")
    if len(items) > MAX_PINS:
        raise InputError(f"{source}: {len(items)} pins, at most {MAX_PINS} are taken")
    pins = [
        _one_pin(item, num_vertices, num_faces, f"{source}: pin {i}")
        for i, item in enumerate(items)
    ]
    for i, p in enumerate(pins):
        if p.weight > MAX_PIN_WEIGHT:
            raise InputError(
                f"{source}: pin {i}: 'weight' must be at most {MAX_PIN_WEIGHT:g}, got {p.weight:g}"
            )
        if image_size is not None:
            W, H = image_size
            S = float(max(W, H))
            lo, hi = -PIN_RANGE * S, (PIN_RANGE + 1) * S
            if not (lo <= p.x <= hi and lo <= p.y <= hi):
                raise InputError(
                    f"{source}: pin {i} at ({p.x:g}, {p.y:g}) lies more than {PIN_RANGE:g} "
                    f"image sizes outside the {W}x{H} image"
                )
    return pins


def pins_to_json(pins: Iterable[Pin]) -> list[dict[str, Any]]:
    return [p.to_json() for p in pins]


def pin_corners(pins: Iterable[Pin], faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pins' mesh points as ``(P, 3)`` corner vertex indices and ``(P, 3)`` weights."""
    idx, w = [], []
    for p in pins:
        if p.vertex is not None:
            idx.append([p.vertex] * 3)
            w.append([1.0, 0.0, 0.0])
        else:
            idx.append(list(faces[int(p.face or 0)]))
            w.append(list(p.bary or (1.0, 0.0, 0.0)))
    return np.asarray(idx, np.int64).reshape(-1, 3), np.asarray(w, np.float64).reshape(-1, 3)
