"""Similarity Procrustes alignment (row-vector convention, as the benchmark).

``aligned = scale * source @ rotation + translation`` with ``source`` and
``target`` point sets of shape ``(*, P, 3)``. Note the ROW-vector convention
(``rotation`` multiplies from the right), which is how the published
benchmark writes it: ``v' = b * v @ T + c``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ..errors import InputError

__all__ = ["SimilarityTransform", "similarity_procrustes"]


@dataclass(frozen=True)
class SimilarityTransform:
    """``apply(x) = scale * x @ rotation + translation``.

    Attributes:
        scale: ``(*,)``.
        rotation: ``(*, 3, 3)``, orthogonal; a reflection (det -1) only if
            reflections were allowed and fit better.
        translation: ``(*, 3)``.
    """

    scale: Tensor
    rotation: Tensor
    translation: Tensor

    def apply(self, points: Tensor) -> Tensor:
        """Transform ``(*, N, 3)`` points."""
        return (
            self.scale[..., None, None] * (points @ self.rotation) + self.translation[..., None, :]
        )


def similarity_procrustes(
    source: Tensor, target: Tensor, *, allow_reflection: bool = False, scaling: bool = True
) -> SimilarityTransform:
    """Least-squares similarity transform taking ``source`` onto ``target``.

    Minimises ``sum |scale * source @ R + t - target|^2``. With
    ``allow_reflection=True``, ``R`` is the best ORTHOGONAL matrix (it may be a
    reflection when that fits better), which is the benchmark's
    ``reflection='best'`` choice; otherwise ``R`` is a proper rotation
    (Umeyama's correction).

    Args:
        source: ``(*, P, 3)``.
        target: ``(*, P, 3)``.
        allow_reflection: allow ``det(R) = -1``.
        scaling: fit the scale (otherwise it is 1).

    Returns:
        A :class:`SimilarityTransform`.
    """
    if source.shape != target.shape or source.shape[-1] != 3 or source.dim() < 2:
        raise InputError(
            f"source and target must both be (*, P, 3) of the same shape, got "
            f"{tuple(source.shape)} and {tuple(target.shape)}"
        )
    if source.shape[-2] < 3:
        raise InputError(f"need at least 3 points, got {source.shape[-2]}")
    mu_s = source.mean(-2, keepdim=True)
    mu_t = target.mean(-2, keepdim=True)
    s0 = source - mu_s
    t0 = target - mu_t
    cov = s0.transpose(-1, -2) @ t0  # (*, 3, 3)
    U, S, Vh = torch.linalg.svd(cov)
    R = U @ Vh  # maximises trace(R^T cov) over orthogonal R (row-vector form)
    if not allow_reflection:
        d = torch.sign(torch.linalg.det(R))
        d = torch.where(d == 0, torch.ones_like(d), d)
        D = torch.ones_like(S)
        D[..., -1] = d
        R = (U * D[..., None, :]) @ Vh
        S = S * D
    if scaling:
        var_s = (s0 * s0).sum(dim=(-1, -2))
        scale = S.sum(-1) / var_s.clamp_min(torch.finfo(source.dtype).tiny)
    else:
        scale = torch.ones(source.shape[:-2], dtype=source.dtype, device=source.device)
    translation = (mu_t - scale[..., None, None] * (mu_s @ R))[..., 0, :]
    return SimilarityTransform(scale=scale, rotation=R, translation=translation)
