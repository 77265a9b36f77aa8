"""Fold an encoder's batch norms into the convolutions before them (a faster CPU step).

A pretrained encoder's BatchNorm layers cost about a quarter of a training
step of the ``mobile`` preset on the CPU (their batch statistics, forward and
backward). :func:`fold_batchnorms` replaces each conv + norm pair by a
:class:`FoldedConv2d`: the norm's running statistics are frozen and its
affine part is applied to the convolution's *weights* (``C_out`` numbers), so
no per-pixel normalisation is left. The parameters stay the conv weight and
the norm's ``weight`` / ``bias``, in the same units as before (folding the
scale into the weights once would leave Adam steps of one size on weights
whose ImageNet scales ``weight / sqrt(var)`` span 0.02 to 107).

It is a norm in eval mode with a trainable affine part, the frozen-statistics
fine-tuning of detection backbones. Off by default (``model.fold_encoder_bn``):
on the synthetic heads the ``mobile`` preset learned far more slowly per step
with its ImageNet statistics frozen than with them trained, more than the
faster step made up for (``docs/experiments.md``, run 15).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["FoldedConv2d", "fold_batchnorms"]


class FoldedConv2d(nn.Module):
    """``bn(conv(x))`` with the norm's statistics frozen, computed as one convolution.

    ``y = conv(x; w * s) + (beta + (b - mean) * s)`` with ``s = weight / sqrt(var
    + eps)``: ``conv.weight``, the norm's ``weight`` and ``bias`` train; the
    running mean and variance are buffers.
    """

    running_mean: Tensor  # buffers, registered in __init__
    inv_std: Tensor

    def __init__(self, conv: nn.Conv2d, bn: nn.BatchNorm2d) -> None:
        super().__init__()
        n = bn.num_features
        self.conv = conv
        mean = bn.running_mean if bn.running_mean is not None else torch.zeros(n)
        var = bn.running_var if bn.running_var is not None else torch.ones(n)
        self.register_buffer("running_mean", mean.detach().clone())
        self.register_buffer("inv_std", torch.rsqrt(var.detach() + bn.eps))
        w = bn.weight.detach().clone() if bn.weight is not None else torch.ones(n)
        b = bn.bias.detach().clone() if bn.bias is not None else torch.zeros(n)
        self.weight = nn.Parameter(w, requires_grad=bn.weight is not None)
        self.bias = nn.Parameter(b, requires_grad=bn.bias is not None)

    def forward(self, x: Tensor) -> Tensor:
        c = self.conv
        s = self.weight * self.inv_std
        b = self.bias - self.running_mean * s
        if c.bias is not None:
            b = b + c.bias * s
        w = c.weight * s.view(-1, *([1] * (c.weight.dim() - 1)))
        return c._conv_forward(x, w, b)


def _pairs(module: nn.Module, example: Tensor) -> list[tuple[str, str]]:
    """``(conv name, batch-norm name)`` where the norm's input is exactly that conv's output."""
    names = {m: n for n, m in module.named_modules()}
    # each conv output is kept alive with its conv, so that no later tensor can
    # take its id and pass for it
    last: dict[int, tuple[nn.Module, Tensor]] = {}
    pairs: list[tuple[str, str]] = []
    hooks = []

    def after_conv(m: nn.Module, _inp: tuple[Tensor, ...], out: Tensor) -> None:
        last[id(out)] = (m, out)

    def before_bn(m: nn.Module, inp: tuple[Tensor, ...]) -> None:
        conv, out = last.get(id(inp[0]), (None, None))
        if out is inp[0] and conv.out_channels == m.num_features:  # type: ignore[union-attr]
            pairs.append((names[conv], names[m]))

    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            hooks.append(m.register_forward_hook(after_conv))
        elif isinstance(m, nn.BatchNorm2d):
            hooks.append(m.register_forward_pre_hook(before_bn))
    was = module.training
    try:
        module.eval()
        with torch.no_grad():
            module(example)
    finally:
        module.train(was)
        for h in hooks:
            h.remove()
    return pairs


def _after_norm(bn: nn.BatchNorm2d) -> nn.Module:
    """What a norm layer does after normalising: timm's ``BatchNormAct2d`` drop + act."""
    act, drop = getattr(bn, "act", None), getattr(bn, "drop", None)
    parts = [m for m in (drop, act) if isinstance(m, nn.Module) and not isinstance(m, nn.Identity)]
    return nn.Sequential(*parts) if parts else nn.Identity()


def _replace(module: nn.Module, name: str, new: nn.Module) -> None:
    parent_name, _, attr = name.rpartition(".")
    setattr(module.get_submodule(parent_name) if parent_name else module, attr, new)


def fold_batchnorms(module: nn.Module, example: Tensor) -> int:
    """Fold every BatchNorm2d fed directly by a Conv2d of ``module`` into it, in place.

    The pairs are found by running ``example`` once (a norm is folded only
    when its input is the very tensor a convolution returned, so a norm after
    an addition or a concatenation stays). Each folded norm is replaced by
    its activation (timm's fused norm-act layers) or by an identity, and its
    conv by a :class:`FoldedConv2d`. Returns
    the number of norms folded. In eval mode the output is unchanged (to
    float rounding).
    """
    pairs = _pairs(module, example)
    for conv_name, bn_name in pairs:
        conv = module.get_submodule(conv_name)
        bn = module.get_submodule(bn_name)
        assert isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d)
        _replace(module, conv_name, FoldedConv2d(conv, bn))
        _replace(module, bn_name, _after_norm(bn))
    return len(pairs)
