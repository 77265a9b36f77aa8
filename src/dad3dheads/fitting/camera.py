"""A head placed in front of a pinhole camera: the fit's state, and its dataset matrices.

The camera is the dataset's (``docs/conventions.md`` §2, §3, §11): a model
point ``v`` goes to the vision-frame point ``X = R (v + o) + t`` (x right, y
down, z forward), ``o`` the rotation-centre offset
:data:`~dad3dheads.geometry.projection.MESH_OFFSET` (so ``t`` is where the
head's anchor sits in the camera), and images at
``(f X_x / X_z + cx, f X_y / X_z + cy)`` with the principal point at the image
centre. :meth:`HeadFit.model_view` and :meth:`HeadFit.projection` are the
dataset's ``MV`` and ``P`` of that camera exactly: ``project_to_image`` with
them gives the same pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry.projection import pinhole_model_view, pinhole_projection
from ..headmodel.posing import pose_vertices

__all__ = ["HeadFit", "default_focal"]


def default_focal(width: int, height: int) -> float:
    """The focal length (pixels) assumed for a photo of unknown camera: a 45-degree
    field of view across its longer side (``f = 1.21 max(W, H)``)."""
    return float(max(width, height)) / (2.0 * np.tan(np.deg2rad(45.0) / 2.0))


@dataclass
class HeadFit:
    """The fitted head and camera of one image (all float64 numpy).

    Attributes:
        width, height: the image's size in pixels.
        rotation: ``(3, 3)`` vision-frame head rotation (the benchmark's
            ``rotation_matrix``).
        translation: ``(3,)`` metres, the anchor in the vision frame.
        focal: pixels (``fx = fy``); the principal point is the image centre.
        shape, expression: all of the head model's coefficients (zeros beyond
            those fitted); ``jaw``: the jaw's opening angle, radians.
    """

    width: int
    height: int
    rotation: np.ndarray
    translation: np.ndarray
    focal: float
    shape: np.ndarray
    expression: np.ndarray
    jaw: float = 0.0

    @property
    def principal(self) -> tuple[float, float]:
        return (self.width / 2.0, self.height / 2.0)

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)`` (``docs/conventions.md`` §11)."""
        cx, cy = self.principal
        return (self.focal, self.focal, cx, cy)

    def model_view(self) -> np.ndarray:
        """The dataset's ``MV``: model space to the graphics camera (4x4)."""
        origin = pose_vertices(np.zeros((1, 3)), self.rotation, self.translation)[0]
        return pinhole_model_view(self.rotation, origin)  # where the model origin goes

    def projection(self) -> np.ndarray:
        """The dataset's ``P`` for this image (4x4)."""
        return pinhole_projection(*self.intrinsics, self.height)

    def project(self, model_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(N, 3)`` model-space points -> ``(N, 2)`` image pixels and ``(N,)`` depth (m)."""
        X = pose_vertices(np.asarray(model_points, np.float64), self.rotation, self.translation)
        cx, cy = self.principal
        z = X[:, 2]
        return np.stack([self.focal * X[:, 0] / z + cx, self.focal * X[:, 1] / z + cy], 1), z

    def to_json(self) -> dict[str, Any]:
        return {
            "width": int(self.width),
            "height": int(self.height),
            "rotation": np.asarray(self.rotation).tolist(),
            "translation": np.asarray(self.translation).tolist(),
            "focal": float(self.focal),
            "shape": np.asarray(self.shape).tolist(),
            "expression": np.asarray(self.expression).tolist(),
            "jaw": float(self.jaw),
        }

    @classmethod
    def from_json(cls, d: Any, num_shape: int, num_expression: int, source: str) -> HeadFit:
        """Read :meth:`to_json`'s dict back; ``source`` names it in errors. Coefficient
        lists shorter than the model's are zero-padded, longer ones refused."""
        try:
            R = np.asarray(d["rotation"], np.float64).reshape(3, 3)
            t = np.asarray(d["translation"], np.float64).reshape(3)
            shape = np.zeros(num_shape)
            expression = np.zeros(num_expression)
            s = np.asarray(d.get("shape", []), np.float64).ravel()
            e = np.asarray(d.get("expression", []), np.float64).ravel()
            if len(s) > num_shape or len(e) > num_expression:
                raise ValueError(
                    f"{len(s)} shape / {len(e)} expression coefficients for a model with "
                    f"{num_shape} / {num_expression}"
                )
            shape[: len(s)], expression[: len(e)] = s, e
            fit = cls(
                width=int(d["width"]),
                height=int(d["height"]),
                rotation=R,
                translation=t,
                focal=float(d["focal"]),
                shape=shape,
                expression=expression,
                jaw=float(d.get("jaw", 0.0)),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{source}: not a head fit ({e})") from None
        values = np.concatenate([R.ravel(), t, shape, expression, [fit.focal, fit.jaw]])
        if not np.isfinite(values).all() or fit.focal <= 0 or t[2] <= 0:
            raise InputError(f"{source}: a head fit needs finite values, focal > 0 and depth > 0")
        return fit

    def copy(self) -> HeadFit:
        return HeadFit(
            width=self.width,
            height=self.height,
            rotation=self.rotation.copy(),
            translation=self.translation.copy(),
            focal=self.focal,
            shape=self.shape.copy(),
            expression=self.expression.copy(),
            jaw=self.jaw,
        )
