import pytest
import torch

from dad3dheads.errors import InputError
from dad3dheads.model.checkpoint import head_model_and_assets, load_model
from dad3dheads.model.config import ModelConfig
from dad3dheads.model.regressor import HeadRegressor
from dad3dheads.model.resize import grid_fold, last_map_size, resize_network, write_resized


def test_grid_fold_is_the_overlapping_cells_of_adaptive_pooling():
    fold = grid_fold(4, 3)
    assert fold.shape == (16, 9)
    torch.testing.assert_close(fold.sum(dim=1), torch.ones(16, dtype=torch.float64))
    # 3 -> 4 along one axis: cells [0], [0, 1], [1, 2], [2]; the 2-D cell (1, 1) of the
    # grid is the mean of map cells (0..1) x (0..1)
    row = fold[1 * 4 + 1].view(3, 3)
    expected = torch.zeros(3, 3, dtype=torch.float64)
    expected[:2, :2] = 0.25
    torch.testing.assert_close(row, expected)
    x = torch.randn(5, 9, dtype=torch.float64)
    pooled = torch.nn.functional.adaptive_avg_pool2d(x.view(5, 1, 3, 3), 4).view(5, 16)
    torch.testing.assert_close(pooled, x @ fold.T)


@pytest.fixture(scope="module")
def grid4_model():
    torch.manual_seed(0)
    cfg = ModelConfig(
        image_size=128, pool_grid=4, rotation_frame="view", rotation_head=True, head_dropout=0.0
    )
    data, assets = head_model_and_assets(cfg)
    model = HeadRegressor(cfg, data, assets).eval()
    # weights far from their initial values, so that a wrong fold shows
    with torch.no_grad():
        for p in model.net.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return model


def test_resized_network_computes_what_the_original_computes_at_the_new_size(grid4_model):
    assert last_map_size(grid4_model, 128) == 4 and last_map_size(grid4_model, 96) == 3
    small = resize_network(grid4_model, 96)
    assert small.cfg.image_size == 96 and small.cfg.pool_grid == 3
    assert small.net.params_head[0].weight.shape[1] == 64 * 9
    x = torch.randn(3, 3, 96, 96)
    with torch.no_grad():
        a, b = grid4_model.run(x), small.run(x)
    for field in ("vertices", "rotation", "translation", "landmarks", "log_focal"):
        torch.testing.assert_close(getattr(b, field), getattr(a, field), rtol=1e-4, atol=1e-4)
    # a grid no larger than the map stays as it is
    same = resize_network(grid4_model, 160)
    assert same.cfg.pool_grid == 4
    with pytest.raises(InputError, match="multiple of 32"):
        resize_network(grid4_model, 100)


def test_written_resized_checkpoint_loads_back_with_its_config(grid4_model, tmp_path):
    from dad3dheads.model.checkpoint import checkpoint_meta, save_slim

    config = {"model": grid4_model.cfg.model_dump()}
    meta = {**checkpoint_meta(grid4_model, config), "label": "t"}
    src = save_slim(tmp_path / "src.pt", meta, grid4_model.net.state_dict())
    out = tmp_path / "small.pt"
    small = write_resized(src, 96, out)
    back = load_model(out)
    assert back.cfg == small.cfg and back.label == "t"
    x = torch.randn(2, 3, 96, 96)
    with torch.no_grad():
        torch.testing.assert_close(back.run(x).vertices, small.run(x).vertices)
