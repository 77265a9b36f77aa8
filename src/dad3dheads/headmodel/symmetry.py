"""Left / right vertex correspondence of a symmetric head mesh."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from ..errors import InputError

if TYPE_CHECKING:
    from .assets import HeadAssets

log = logging.getLogger(__name__)

__all__ = ["mirror_map", "mirror_maps"]


def mirror_map(reference: np.ndarray, tolerance: float | None = None) -> np.ndarray:
    """Vertex ``i`` -> the vertex at its mirror image ``(-x, y, z)`` on ``reference`` ``(V, 3)``.

    ``reference`` must be symmetric about ``x = 0`` (the open model's template
    is, exactly; FLAME's to within a fraction of a millimetre). With
    ``tolerance`` (same units) a mesh whose mirror pairs are farther apart is
    refused with a ``ValueError``.
    """
    from scipy.spatial import cKDTree

    ref = np.asarray(reference, dtype=np.float64)
    if ref.ndim != 2 or ref.shape[1] != 3:
        raise InputError(f"expected (V, 3) vertices, got shape {ref.shape}")
    dist, idx = cKDTree(ref).query(ref * np.array([-1.0, 1.0, 1.0]))
    log.info("mirror map: max pair distance %.3g (mesh units)", dist.max())
    if tolerance is not None and dist.max() > tolerance:
        raise InputError(
            f"the mesh is not left/right symmetric: a vertex's mirror image is {dist.max():.3g} "
            f"from the nearest vertex (tolerance {tolerance:g})"
        )
    return idx.astype(np.int64)


def mirror_maps(
    template: np.ndarray, assets: HeadAssets, tolerance: float = 1e-3
) -> tuple[Tensor, Tensor]:
    """The left/right maps of a head model: its vertices and its 68 landmarks.

    ``template`` ``(V, 3)`` (metres) and its 68 landmarks (from ``assets``)
    must be symmetric about ``x = 0``: the vertices to within ``tolerance``,
    the landmarks (barycentric points, a little looser) to within twice it,
    and each map must pair its points one to one (``map[map] == identity``);
    otherwise a ``ValueError`` says which. Flip averaging at test time and
    the flip augmentation use these maps.
    """
    template = np.asarray(template, dtype=np.float64)
    landmarks = assets.landmarks68(torch.as_tensor(template)[None])[0].numpy()
    maps = (
        mirror_map(template, tolerance=tolerance),
        mirror_map(landmarks, tolerance=2 * tolerance),
    )
    for name, m in zip(("vertex", "landmark"), maps, strict=True):
        if not np.array_equal(m[m], np.arange(len(m))):
            raise InputError(f"the {name} mirror map does not pair the points one to one")
    return torch.as_tensor(maps[0]), torch.as_tensor(maps[1])
