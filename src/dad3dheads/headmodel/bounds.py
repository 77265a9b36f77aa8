"""The valid ranges of a head model's coefficients.

A network or a fit that may leave these ranges produces heads the model was
never meant to make (a 15-times ``tongueOut`` is a ribbon out of the mouth).
:func:`coefficient_bounds` gives, per model:

* **open model** (``dad3d ... --model open``): identity coefficients are in
  standard deviations, the 8 age / gender cells' means lie on 7 "group"
  components (``extras["identity_group_means"]``, up to 1.7 SD), and the
  sampler draws N(0, 1) around a cell mean; so a component may go
  :data:`SHAPE_SD_LIMIT` SD beyond the largest cell mean's magnitude (4 SD:
  0.7 % of sampled heads have one of their 113 within-cell components beyond). The 52
  FaceUnits expression weights are blendshape weights in [0, 1]. The jaw
  opens about x from slightly closed (-0.05 rad) to 1.2 times the model's
  full ``jawOpen`` angle (``metadata["jaw_open_angle_rad"]``); sideways and
  twist +-0.1 rad.
* **FLAME** and other models without that metadata: shape and expression
  coefficients within +-:data:`SHAPE_SD_LIMIT` (FLAME's are unit-variance
  PCA coefficients); the jaw as above with FLAME's 0.5 rad opening.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .model import HeadModelData

__all__ = ["SHAPE_SD_LIMIT", "CoefficientBounds", "coefficient_bounds"]

#: standard deviations a coefficient may go beyond the model's own means
SHAPE_SD_LIMIT = 4.0
#: the jaw's opening when a model does not say (FLAME's mouth is wide open at ~0.5 rad)
DEFAULT_JAW_OPEN_RAD = 0.5
_JAW_SIDE_RAD = 0.1


@dataclass(frozen=True)
class CoefficientBounds:
    """Lower and upper bounds, each a float64 array: ``shape (S,)``, ``expression (E,)``,
    ``jaw (3,)`` (axis-angle, radians)."""

    shape_low: np.ndarray
    shape_high: np.ndarray
    expression_low: np.ndarray
    expression_high: np.ndarray
    jaw_low: np.ndarray
    jaw_high: np.ndarray

    def as_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` of the packed ``shape | expression | jaw`` vector."""
        low = np.concatenate([self.shape_low, self.expression_low, self.jaw_low])
        high = np.concatenate([self.shape_high, self.expression_high, self.jaw_high])
        return low, high


def coefficient_bounds(
    data: HeadModelData, num_shape: int | None = None, num_expression: int | None = None
) -> CoefficientBounds:
    """The valid ranges of ``data``'s first ``num_shape`` / ``num_expression``
    coefficients (module docstring)."""
    S = data.num_shape if num_shape is None else int(num_shape)
    E = data.num_expression if num_expression is None else int(num_expression)
    if not (0 <= S <= data.num_shape and 0 <= E <= data.num_expression):
        raise InputError(
            f"{data.name}: {S} shape / {E} expression components asked, the model has "
            f"{data.num_shape} / {data.num_expression}"
        )
    means = data.extras.get("identity_group_means")
    if means is not None:
        reach = np.abs(np.asarray(means, np.float64)).max(axis=0)[:S]
    else:
        reach = np.zeros(S)
    shape_high = reach + SHAPE_SD_LIMIT
    names = data.metadata.get("expression_names")
    if names is not None and len(names) >= E:  # FaceUnits-style blendshape weights
        e_low, e_high = np.zeros(E), np.ones(E)
    else:
        e_low, e_high = np.full(E, -SHAPE_SD_LIMIT), np.full(E, SHAPE_SD_LIMIT)
    jaw_open = float(data.metadata.get("jaw_open_angle_rad", DEFAULT_JAW_OPEN_RAD))
    return CoefficientBounds(
        shape_low=-shape_high,
        shape_high=shape_high,
        expression_low=e_low,
        expression_high=e_high,
        jaw_low=np.array([-0.05, -_JAW_SIDE_RAD, -_JAW_SIDE_RAD]),
        jaw_high=np.array([1.2 * jaw_open, _JAW_SIDE_RAD, _JAW_SIDE_RAD]),
    )
