"""ONE ordered parameter vector, derived from the head model: widths, packing, unpacking.

Order (``docs/conventions.md`` §12): ``shape | expression | jaw (3, axis-angle) |
rotation (6D) | translation (3) | scale (1)``. FLAME with the paper's settings
gives 300 + 100 + 3 + 6 + 3 + 1 = 413. NOTE: the authors' released
``FlameParams`` packs rotation before jaw; loading their weights needs that
permutation (:meth:`ParameterSpec.permutation_from`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ..errors import InputError

__all__ = ["HeadParams", "ParameterSpec"]


@dataclass
class HeadParams:
    """Unpacked parameters, each ``(B, width)``."""

    shape: Tensor
    expression: Tensor
    jaw: Tensor
    rotation: Tensor
    translation: Tensor
    scale: Tensor


@dataclass(frozen=True)
class ParameterSpec:
    """Names and widths, in order; everything else is derived from them."""

    fields: tuple[tuple[str, int], ...]

    @classmethod
    def for_head_model(cls, num_shape: int, num_expression: int) -> ParameterSpec:
        return cls(
            (
                ("shape", num_shape),
                ("expression", num_expression),
                ("jaw", 3),
                ("rotation", 6),
                ("translation", 3),
                ("scale", 1),
            )
        )

    @property
    def size(self) -> int:
        return sum(w for _, w in self.fields)

    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, width in self.fields:
            out[name] = slice(start, start + width)
            start += width
        return out

    def unpack(self, vector: Tensor) -> HeadParams:
        if vector.shape[-1] != self.size:
            raise InputError(f"expected (B, {self.size}) parameters, got {tuple(vector.shape)}")
        s = self.slices()
        return HeadParams(**{name: vector[..., sl] for name, sl in s.items()})

    def pack(self, params: HeadParams) -> Tensor:
        parts = []
        for name, width in self.fields:
            t = getattr(params, name)
            if t.shape[-1] != width:
                raise InputError(f"{name} must have {width} columns, got {t.shape[-1]}")
            parts.append(t)
        return torch.cat(parts, dim=-1)

    def permutation_from(self, other_order: tuple[str, ...]) -> Tensor:
        """Indices ``p`` with ``ours = theirs[..., p]`` for a vector packed in ``other_order``."""
        widths = dict(self.fields)
        start, theirs = 0, {}
        for name in other_order:
            theirs[name] = torch.arange(start, start + widths.get(name, 0))
            start += widths.get(name, 0)
        return torch.cat([theirs[name] for name, _ in self.fields])
