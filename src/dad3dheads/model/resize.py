"""A trained network carried to another crop size, its pooling grid folded exactly.

The heads of a ``pool_grid`` g network read the mean of each cell of a g x g grid over the
last stage's map (``DAD3DNet.pool``). At another crop size the map is another size: at
96 px MobileNetV2's stride-32 map is 3 x 3, and a 4 x 4 grid over it averages
overlapping cells, a fixed linear map ``P`` (16 x 9) from the map to the grid. The heads'
first linear layer ``W`` then computes ``W (P x)``, which equals ``(W P) x``: a network with
the grid of the new map's size and first layers ``W P`` computes exactly what the old one
computes at the new size, with fewer inputs per head (:func:`resize_network`). Training
at the new size starts from there (``model.init_from``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from ..errors import InputError
from .checkpoint import checkpoint_meta, head_model_and_assets, load_model, save_slim
from .dad3dnet import POOL_GRID_CHANNELS
from .regressor import HeadRegressor

__all__ = ["grid_fold", "last_map_size", "resize_network", "write_resized"]

#: the heads whose first linear layer reads the pooled grid
_HEADS = ("params_head", "rotation_head", "landmarks_head", "focal_head")


def last_map_size(model: HeadRegressor, image_size: int) -> int:
    """Side of the last stage's map (the heads' input) for square crops of ``image_size``."""
    with torch.no_grad():
        out = _last_stage(model, torch.zeros(1, 3, image_size, image_size))
    return int(out.shape[-1])


def _last_stage(model: HeadRegressor, image: Tensor) -> Tensor:
    """The last stage's map for ``image`` (what ``DAD3DNet.pool`` reads), computed by
    hooking the pooling so that nothing of the forward pass is restated here."""
    seen: list[Tensor] = []
    net = model.net
    original = net.pool

    def spy(y: Tensor) -> Tensor:
        seen.append(y)
        return original(y)

    net.pool = spy  # type: ignore[method-assign]
    try:
        net(image)
    finally:
        del net.pool
    return seen[0]


def grid_fold(old_grid: int, side: int) -> Tensor:
    """``P`` ``(old_grid**2, side**2)``: the cells of ``adaptive_avg_pool2d(x, old_grid)`` as
    weights of the cells of a ``side`` x ``side`` map, row-major as ``flatten`` orders them."""
    basis = torch.eye(side * side, dtype=torch.float64).view(side * side, 1, side, side)
    pooled = F.adaptive_avg_pool2d(basis, old_grid).view(side * side, old_grid * old_grid)
    return pooled.T.contiguous()


def resize_network(model: HeadRegressor, image_size: int) -> HeadRegressor:
    """``model`` for crops of ``image_size``, its pooling grid the size of the new last map.

    The result computes what ``model`` computes on crops of that size (the heads' first
    layers folded, module docstring), to float rounding. A network that pools the mean
    (``pool_grid`` 1) needs no fold; one whose grid is already no larger than the map keeps
    its grid (a finer grid than the map has nothing to fold into).
    """
    if image_size < 32 or image_size % 32:
        raise InputError(
            f"image_size must be a multiple of 32 (the encoder's stride), got {image_size}"
        )
    cfg = model.cfg
    side = last_map_size(model, image_size)
    grid = cfg.pool_grid if cfg.pool_grid == 1 or cfg.pool_grid <= side else side
    new_cfg = cfg.model_copy(
        update={"image_size": image_size, "pool_grid": grid, "init_from": None}
    )
    data, assets = head_model_and_assets(new_cfg)
    out = HeadRegressor(new_cfg, data, assets)
    state = {k: v.clone() for k, v in model.net.state_dict().items()}
    if grid != cfg.pool_grid:
        fold = grid_fold(cfg.pool_grid, side)
        for head in _HEADS:
            key = f"{head}.0.weight"
            if key not in state:
                continue
            w = state[key].double().view(-1, POOL_GRID_CHANNELS, cfg.pool_grid**2)
            state[key] = (w @ fold).reshape(w.shape[0], -1).to(state[key].dtype)
    out.net.load_state_dict(state)
    out.label = model.label
    out.config = _resized_config(model.config, image_size, grid)
    return out.eval()


def _resized_config(config: dict[str, Any] | None, image_size: int, grid: int) -> dict[str, Any]:
    config = dict(config or {})
    section = dict(config.get("model", {}))
    section.update(image_size=image_size, pool_grid=grid, init_from=None)
    config["model"] = section
    return config


def write_resized(checkpoint: str | Path, image_size: int, out: str | Path) -> HeadRegressor:
    """Read a dad3d checkpoint, resize its network (:func:`resize_network`) and write a slim
    checkpoint of the result to ``out`` (atomically), ready for ``model.init_from``."""
    resized = resize_network(load_model(checkpoint), image_size)
    assert resized.config is not None
    meta = checkpoint_meta(resized, resized.config)
    meta.update(label=resized.label, weights="trained", resized_from=Path(checkpoint).name)
    save_slim(out, meta, resized.net.state_dict())
    return resized
