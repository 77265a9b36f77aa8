"""Distributed training for real: ``dad3d train ... trainer.devices=2 trainer.strategy=ddp``
on the CPU (gloo), against one process with the same global batch.

Two processes of 2 samples see, step by step, the samples one process of 4 sees
(``train/sampling.py``: tested exactly below) and DDP averages their gradients. What
still differs on a CPU is BatchNorm: each process normalises its 2 samples by their own
statistics (torch's SyncBatchNorm runs on GPUs only; ``docs/scale.md``), and random
draws (dropout, batch augmentation) are each process's own. So the runs compared have
neither dropout nor augmentation, and samples that all hold the same head: any share of
a batch then has the batch's statistics, and the two-process run must give the
one-process weights (the gradient averaging, the steps, the optimiser and its schedule)
as closely as the same one-process run on one thread instead of two does: the order of
float sums alone moves a few Adam steps' weights that far. The step count shows the two
processes (one process of 2 would take twice the steps).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from dad3dheads.cli.main import main
from dad3dheads.train.sampling import EpochBatches, RankShare
from tests.helpers import SMALL_MODEL

REPO = Path(__file__).resolve().parents[2]


def test_two_processes_share_the_global_batches_of_one():
    one = list(EpochBatches(22, 4, seed=3))
    two = [list(RankShare(EpochBatches(22, 2, seed=3), 2, r)) for r in (0, 1)]
    assert len(one) == len(two[0]) == len(two[1]) == 5  # 22 // 4 steps either way
    for step, batch in enumerate(one):
        assert sorted(batch) == sorted(two[0][step] + two[1][step])
    again = EpochBatches(22, 4, seed=3)
    again.set_epoch(1)
    assert list(again) != one and list(EpochBatches(22, 4, seed=3)) == one


def test_synchronised_batchnorm_is_refused_on_the_cpu(tmp_path):
    from dad3dheads.errors import InputError
    from dad3dheads.train import load_config
    from dad3dheads.train.fit import fit

    cfg = load_config(
        None,
        [
            *SMALL_MODEL,
            f"trainer.out_dir={tmp_path}",
            "trainer.accelerator=cpu",
            "trainer.sync_batchnorm=true",
            f"data.root={tmp_path / 'none'}",
        ],
    )
    with pytest.raises(InputError, match="sync_batchnorm=true needs GPUs"):
        fit(cfg, progress=False)


def _args(root: Path, out: Path, batch: int, devices: int) -> list[str]:
    return [
        "train",
        *SMALL_MODEL,
        "model.head_dropout=0",  # each process would draw its own dropout masks
        f"data.root={root}",
        f"trainer.out_dir={out}",
        f"data.batch_size={batch}",
        "data.num_workers=0",
        "data.cache=true",  # fixed crops: every copy of the head is the same crop
        # per-batch random augmentation draws each process's own numbers: off
        "data.aug_zoom=0",
        "data.aug_shift=0",
        "data.aug_color=0",
        "trainer.max_epochs=1",
        "trainer.accelerator=cpu",
        f"trainer.devices={devices}",
        "trainer.strategy=" + ("ddp" if devices > 1 else "auto"),
        "--no-progress",
    ]


def _train(
    root: Path, out: Path, batch: int, devices: int, threads: int | None = None
) -> dict[str, torch.Tensor]:
    args = _args(root, out, batch, devices)
    if devices > 1 or threads:  # Lightning starts DDP's second process by running it again
        env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
        if threads:
            env["OMP_NUM_THREADS"] = str(threads)
        run = subprocess.run(
            [sys.executable, "-m", "dad3dheads.cli.main", *args],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert run.returncode == 0, run.stderr[-3000:]
        assert run.stdout.count("best checkpoint:") == 1, run.stdout
    else:
        assert main(args) == 0
    ckpt = torch.load(out / "checkpoints" / "last.ckpt", weights_only=False)
    assert ckpt["global_step"] == 16 // (batch * devices)
    return ckpt["state_dict"]


def _distance(a: dict, b: dict) -> float:
    """The L2 distance between two networks' trained weights (BatchNorm's running
    statistics left out)."""
    return (
        sum(
            float(((a[k] - b[k]).double() ** 2).sum())
            for k in a
            if a[k].is_floating_point() and "running" not in k and k.startswith("model.net.")
        )
        ** 0.5
    )


def test_ddp_on_two_cpu_processes_trains_as_one_process_of_the_global_batch(tmp_path):
    import lightning as L

    from dad3dheads.train import DAD3DLightning, load_config

    root = tmp_path / "d"
    synth = ["synth", "--out", str(root), "--train", "1", "--val", "4", "--seed", "5"]
    assert main([*synth, "--size", "96", "96", "--no-progress"]) == 0
    split = root / "DAD-3DHeadsDataset" / "train" / "train.json"
    (head,) = json.loads(split.read_text())
    split.write_text(json.dumps([{**head, "item_id": f"copy_{k:02d}"} for k in range(16)]))
    # one process on one thread and on two: only the order of float sums differs, and
    # training (Adam's first steps go by the gradients' signs) carries that along
    one = _train(root, tmp_path / "one", 4, 1, threads=1)
    threads = _train(root, tmp_path / "two_threads", 4, 1, threads=2)
    ddp = _train(root, tmp_path / "ddp", 2, 2)
    # the weights the runs started from (train/fit.py: seeded, then the module made)
    cfg = load_config(None, _args(root, tmp_path / "x", 4, 1)[1:-1])
    L.seed_everything(cfg.trainer.seed)
    start = DAD3DLightning(cfg.to_dict(), init_pretrained=True).state_dict()
    moved, noise, gap = _distance(one, start), _distance(threads, one), _distance(ddp, one)
    assert moved > 0 and 0 < noise < 0.5 * moved, (noise, moved)
    assert gap <= 2 * noise, (gap, noise, moved)
