"""Cameras for the rasteriser, in the vision frame of ``docs/conventions.md`` §3.

Camera-frame points: x right, y DOWN, z FORWARD (points in front of the camera
have ``z > 0``). Pixels: continuous coordinates with the origin at the top-left
CORNER of the image, pixel column ``i``, row ``j`` centred at
``(i + 0.5, j + 0.5)`` (§5). In this convention rendering at ``k`` times the
resolution is exactly ``p -> k p`` (:meth:`PerspectiveCamera.scaled`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["Camera", "OrthographicCamera", "PerspectiveCamera"]


def _check_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (N, 3), got {p.shape}")
    return p


def _check_size(width: int, height: int) -> None:
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
            raise InputError(f"camera {name} must be a positive integer, got {value!r}")


def _check_finite(**values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(float(value)):
            raise InputError(f"camera {name} must be finite, got {value!r}")


@dataclass(frozen=True)
class PerspectiveCamera:
    """A pinhole camera at the origin of the vision frame, looking along +z.

    ``x_pix = fx * X / Z + cx``, ``y_pix = fy * Y / Z + cy`` (corner-origin
    pixels), depth ``Z``. Only surfaces with ``near <= Z <= far`` are drawn.

    Attributes:
        fx, fy: focal lengths in pixels (non-zero; negative values mirror).
        cx, cy: principal point in corner-origin pixels (``width / 2`` is the
            centre of the image).
        width, height: image size in pixels.
        near, far: depth range kept by the renderer (``0 < near < far``).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    near: float = 0.01
    far: float = 100.0

    def __post_init__(self) -> None:
        _check_size(self.width, self.height)
        _check_finite(fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy, near=self.near)
        if self.fx == 0 or self.fy == 0:
            raise InputError(f"camera focal lengths must be non-zero, got {self.fx}, {self.fy}")
        if not (0 < self.near < self.far):
            raise InputError(f"camera needs 0 < near < far, got near={self.near}, far={self.far}")

    @property
    def is_perspective(self) -> bool:
        """True: depth is interpolated perspective-correctly."""
        return True

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project camera-frame points to pixels.

        Args:
            points: ``(N, 3)`` camera-frame points (vision frame).

        Returns:
            ``(N, 3)`` float64: pixel x, pixel y (corner origin) and depth ``Z``.
            Points with ``Z <= 0`` give non-finite or mirrored pixels.
        """
        p = _check_points(points)
        out = np.empty_like(p)
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_z = 1.0 / z
        out[:, 0] = self.fx * p[:, 0] * inv_z + self.cx
        out[:, 1] = self.fy * p[:, 1] * inv_z + self.cy
        out[:, 2] = z
        return out

    def scaled(self, k: int) -> PerspectiveCamera:
        """The same camera for an image ``k`` times larger (pixels ``p -> k p``)."""
        return PerspectiveCamera(
            self.fx * k,
            self.fy * k,
            self.cx * k,
            self.cy * k,
            self.width * k,
            self.height * k,
            self.near,
            self.far,
        )


@dataclass(frozen=True)
class OrthographicCamera:
    """An orthographic camera: ``pixel = scale * (x, y) + (cx, cy)``, depth ``z``.

    Smaller ``z`` is nearer; every depth is drawn (no near / far range).

    Attributes:
        scale: pixels per unit of x and y (non-zero).
        cx, cy: pixel of the camera-frame point ``x = y = 0`` (corner origin).
        width, height: image size in pixels.
    """

    scale: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        _check_size(self.width, self.height)
        _check_finite(scale=self.scale, cx=self.cx, cy=self.cy)
        if self.scale == 0:
            raise InputError("orthographic camera scale must be non-zero")

    @property
    def is_perspective(self) -> bool:
        """False: attributes are interpolated linearly in screen space."""
        return False

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project camera-frame points to pixels.

        Args:
            points: ``(N, 3)`` camera-frame points.

        Returns:
            ``(N, 3)`` float64: pixel x, pixel y (corner origin) and depth ``z``.
        """
        p = _check_points(points)
        out = np.empty_like(p)
        out[:, 0] = self.scale * p[:, 0] + self.cx
        out[:, 1] = self.scale * p[:, 1] + self.cy
        out[:, 2] = p[:, 2]
        return out

    def scaled(self, k: int) -> OrthographicCamera:
        """The same camera for an image ``k`` times larger (pixels ``p -> k p``)."""
        return OrthographicCamera(
            self.scale * k, self.cx * k, self.cy * k, self.width * k, self.height * k
        )


Camera = PerspectiveCamera | OrthographicCamera
