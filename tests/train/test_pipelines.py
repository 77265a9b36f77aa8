"""The two training pipelines (``data.cache`` true and false) do the same to a batch: the
``data.aug_*`` augmentation, normalisation, visibility and heatmaps in one batch step;
the uncached pipeline's random boxes change with the epoch and repeat for a seed."""

from types import SimpleNamespace

import pytest
import torch

from dad3dheads.train import load_config
from tests.helpers import SMALL_MODEL

SMALL = [*SMALL_MODEL, "data.batch_size=2", "data.num_workers=0", "trainer.log_every_n_steps=1"]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    from dad3dheads.synth import SynthConfig, synthesize

    out = tmp_path_factory.mktemp("pipelines") / "d"
    synthesize(
        out, {"train": 4, "val": 2}, SynthConfig(width=96, height=96, antialias=1), progress=False
    )
    return out


def _module(root, tmp_path, *extra):
    from dad3dheads.train.datamodule import DAD3DDataModule

    over = [*SMALL, f"data.root={root}", f"trainer.out_dir={tmp_path / 'run'}", *extra]
    return DAD3DDataModule(load_config(None, over))


def _first(loader):
    return next(iter(loader))


def test_both_pipelines_give_the_same_batches_and_augment_them_alike(root, tmp_path):
    cached = _module(root, tmp_path, "data.cache=true")
    plain = _module(root, tmp_path, "data.cache=false")
    # the same samples at the evaluation box, through each pipeline's loader
    a = _first(torch.utils.data.DataLoader(cached._cached("val"), batch_size=2))
    b = _first(torch.utils.data.DataLoader(plain._dataset("val", False), batch_size=2))
    for training in (False, True):
        outs = []
        for dm, raw in ((cached, a), (plain, b)):
            dm.trainer = SimpleNamespace(training=training)
            batch = {k: v.clone() if torch.is_tensor(v) else v for k, v in raw.items()}
            torch.manual_seed(7)  # the same augmentation draws for both
            outs.append(dm.on_after_batch_transfer(batch, 0))
        x, y = outs
        # the cache keeps images as uint8: half a level of 255, in normalised units
        torch.testing.assert_close(x["image"], y["image"], atol=0.5 / 255 / 0.224 + 1e-6, rtol=0)
        for key in ("landmarks_crop", "landmarks_visible", "heatmaps", "crop"):
            torch.testing.assert_close(x[key], y[key].to(x[key].dtype))
        moved = not torch.equal(x["landmarks_crop"], a["landmarks_crop"])
        assert moved == training  # data.aug_* (defaults: on) in training only, in both


def test_augmentation_off_leaves_training_batches_as_they_are(root, tmp_path):
    dm = _module(root, tmp_path, "data.aug_zoom=0", "data.aug_shift=0", "data.aug_color=0")
    raw = _first(torch.utils.data.DataLoader(dm._dataset("val", False), batch_size=2))
    dm.trainer = SimpleNamespace(training=True)
    out = dm.on_after_batch_transfer(dict(raw), 0)
    torch.testing.assert_close(out["landmarks_crop"], raw["landmarks_crop"])
    assert out["heatmaps"].shape == (2, 68, 16, 16)


def test_each_epoch_draws_new_random_boxes_and_a_seed_repeats_them(root, tmp_path, monkeypatch):
    """``dad3d train`` with ``data.cache: false`` calls ``set_epoch`` as each epoch starts:
    the boxes of epoch 1 are not those of epoch 0, and another run of the same seed
    draws the same ones."""
    from dad3dheads.data.torch_dataset import DAD3DHeadsDataset
    from dad3dheads.train import fit

    drawn: list[tuple[int, int, tuple[float, ...]]] = []
    original = DAD3DHeadsDataset._extension

    def record(self, index):
        ext = original(self, index)
        if self.train:
            drawn.append((self.epoch, index, ext))
        return ext

    monkeypatch.setattr(DAD3DHeadsDataset, "_extension", record)
    runs = []
    for k in range(2):
        drawn.clear()
        over = [*SMALL, f"data.root={root}", f"trainer.out_dir={tmp_path / f'run{k}'}"]
        fit(load_config(None, [*over, "trainer.max_epochs=2"]), progress=False)
        runs.append({(e, i): ext for e, i, ext in drawn})
    first, second = runs
    assert {e for e, _ in first} == {0, 1} and len(first) == 8
    assert all(first[(0, i)] != first[(1, i)] for i in range(4))
    assert first == second
