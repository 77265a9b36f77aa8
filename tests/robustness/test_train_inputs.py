"""``dad3d train``'s inputs (issue 24): every config value is checked against its field's
type and range, a training set smaller than one batch and a ``--resume`` file that is not
a training checkpoint are refused before anything trains, with the reason; a fit that
writes no checkpoint does not report success; a code-running ``--resume`` file is
refused unread."""

from __future__ import annotations

import json
import os
import pickle
import re
import shutil
import time

import pytest
import torch

from dad3dheads.cli.main import main
from dad3dheads.train import fit, load_config
from tests.helpers import SMALL_MODEL

SMALL = [*SMALL_MODEL, "data.num_workers=0", "trainer.max_epochs=1", "trainer.log_every_n_steps=1"]


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    """A synthetic dataset of 3 training and 2 validation samples."""
    from dad3dheads.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("three") / "d"
    synthesize(
        root, {"train": 3, "val": 2}, SynthConfig(width=96, height=96, antialias=1), progress=False
    )
    return root


# ------------------------------------------------------------------ config values
@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("trainer.max_time_minutes=soon", "a number or null"),
        ("data.cache=maybe", r"a boolean \(true/false, yes/no or 1/0\)"),
        ("data.cache=on", "a boolean"),
        ("data.cache=2", "a boolean"),
        ("model.rotation_head=none", "a boolean"),
        ("trainer.max_epochs=abc", "an integer"),
        ("data.batch_size=2.5", "an integer"),
        ("data.batch_size=true", "an integer"),
        ("optim.lr=fast", "a number"),
        ("optim.lr=nan", "a number"),
        ("model.heatmap_prior=high", "a number or null"),
        ("data.real_share=half", "a number"),
    ],
)
def test_override_of_the_wrong_type_names_key_value_and_type(override, expected):
    key, _, value = override.partition("=")
    with pytest.raises(ValueError) as info:
        load_config(None, [override])
    message = str(info.value)
    assert message.startswith(f"override {override!r}: {key} must be ")
    assert repr(value) in message
    assert re.search(expected, message), message


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("data.batch_size=0", ">= 1"),
        ("data.num_workers=-1", ">= 0"),
        ("trainer.max_epochs=0", ">= 1"),
        ("trainer.max_time_minutes=0", "> 0 or null"),
        ("trainer.log_every_n_steps=0", ">= 1"),
        ("trainer.num_nodes=0", ">= 1"),
        ("trainer.seed=-1", "in \\[0, 4294967295\\]"),
        ("optim.lr=0", "> 0"),
        ("optim.lr=-1e-3", "> 0"),
        ("optim.weight_decay=-1", ">= 0"),
        ("optim.plateau_factor=1", "in \\(0, 1\\)"),
        ("optim.plateau_patience=-1", ">= 0"),
        ("optim.min_lr_ratio=2", "in \\[0, 1\\]"),
        ("loss.landmarks=-1", ">= 0"),
        ("loss.heatmap_loss=l2", "'soft_iou' or 'awing'"),
        ("data.heatmap_sigma=0", "> 0"),
        ("model.image_size=0", "a multiple of 32, >= 32"),
        ("model.feature_size=0", ">= 1"),
    ],
)
def test_override_out_of_range_names_key_and_range(override, expected):
    key, _, _ = override.partition("=")
    with pytest.raises(ValueError, match=rf"^override '{override}': {key} must be {expected}"):
        load_config(None, [override])


def test_accepted_spellings():
    for text, value in [("true", True), ("yes", True), ("1", True), ("NO", False), ("0", False)]:
        assert load_config(None, [f"data.cache={text}"]).data.cache is value
    cfg = load_config(
        None,
        [
            "trainer.max_time_minutes=null",
            "model.assets=none",
            "model.heatmap_prior=None",
            "trainer.max_epochs=5.0",
            "optim.lr=3e-4",
            "data.train_split=010",  # a string field keeps the text as written
            "trainer.precision=16",
            "trainer.devices=[0, 1]",
            "data.real_val=a.json,b.json",
            "data.cache=yes",
        ],
    )
    assert cfg.trainer.max_time_minutes is None and cfg.model.assets is None
    assert cfg.model.heatmap_prior is None and cfg.trainer.max_epochs == 5
    assert cfg.optim.lr == 3e-4 and cfg.data.train_split == "010"
    assert cfg.trainer.precision == "16" and cfg.trainer.devices == [0, 1]
    assert cfg.data.real_val == "a.json,b.json"
    assert load_config(None, ["trainer.max_time_minutes=5"]).trainer.max_time_minutes == 5.0
    for path in ("configs/mobile.yaml", "configs/paper.yaml"):
        load_config(path)


def test_yaml_values_are_checked_and_name_the_file(tmp_path):
    path = tmp_path / "exp.yaml"
    for text, message in [
        ("data:\n  cache: maybe\n", "data.cache must be a boolean .*, got 'maybe'"),
        ("trainer:\n  max_time_minutes: soon\n", "trainer.max_time_minutes must be a number"),
        ("data:\n  batch_size: [4]\n", r"data.batch_size must be an integer, got \[4\]"),
        ("data:\n  batch_size: 0\n", "data.batch_size must be >= 1, got 0"),
        ("optim:\n  lr: -0.1\n", "optim.lr must be > 0"),
        ("model:\n  encoder: {a: 1}\n", "model.encoder must be a string"),
        ("- model\n", "expected a mapping of sections"),
        ("data: 5\n", "section 'data' must be a mapping"),
        ("modell:\n  x: 1\n", "unknown sections"),
        ("trainer:\n  max_epoch: 3\n", r"unknown keys \['max_epoch'\]"),
    ]:
        path.write_text(text)
        with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: .*{message}"):
            load_config(path)
    path.write_text("data:\n  cache: yes\n  batch_size: '8'\noptim:\n  lr: 3e-4\nmodel:\n")
    cfg = load_config(path, ["trainer.max_epochs=2"])
    assert cfg.data.cache is True and cfg.data.batch_size == 8 and cfg.optim.lr == 3e-4
    # a bad override on top of a file names the override, not the file
    with pytest.raises(ValueError, match=r"^override 'data\.cache=perhaps': data\.cache"):
        load_config(path, ["data.cache=perhaps"])
    with pytest.raises(ValueError, match=r"^override 'train.max_epochs=2': unknown section"):
        load_config(path, ["train.max_epochs=2"])


def test_cli_prints_a_type_error_as_one_line(capsys):
    for override in ("trainer.max_time_minutes=soon", "data.cache=maybe"):
        assert main(["train", override, "--no-progress"]) == 1
        err = capsys.readouterr().err
        assert err.startswith(f"dad3d train: error: override '{override}'")
        assert "Traceback" not in err


# ------------------------------------------------------------------ too few samples
def test_a_set_smaller_than_one_batch_is_refused_before_training(three, tmp_path, capsys):
    out = tmp_path / "run"
    over = [*SMALL, f"data.root={three}", f"trainer.out_dir={out}", "data.batch_size=4"]
    start = time.perf_counter()
    with pytest.raises(ValueError) as info:
        fit(load_config(None, over), progress=False)
    assert time.perf_counter() - start < 30  # no network built, nothing trained
    message = str(info.value)
    assert "train.json: the training split 'train' has 3 samples" in message
    assert "fewer than one batch (data.batch_size=4)" in message and "drop_last" in message
    assert "data.batch_size=3" in message
    assert not out.exists()

    assert main(["train", *over, "--no-progress"]) == 1
    captured = capsys.readouterr()
    assert captured.err.startswith("dad3d train: error: ") and "has 3 samples" in captured.err
    assert "best checkpoint" not in captured.out and "Traceback" not in captured.err
    assert not out.exists()


def test_batch_check_counts_processes_mixed_batches_and_validation(three, tmp_path):
    from dad3dheads.train.fit import check_training_batches

    base = [*SMALL, f"data.root={three}"]
    assert check_training_batches(load_config(None, [*base, "data.batch_size=3"])) == 3
    with pytest.raises(ValueError, match=r"3 samples, 2 for each of 2 processes.*batch_size=2"):
        check_training_batches(load_config(None, [*base, "data.batch_size=3"]), processes=2)
    mixed = [*base, "data.cache=true", "data.real_train=x.json", "data.real_share=0.25"]
    with pytest.raises(
        ValueError,
        match=r"data\.batch_size=8 takes 6 of them beside 2 of data\.real_train.*"
        r"data\.batch_size=4 ",
    ):
        check_training_batches(load_config(None, [*mixed, "data.batch_size=8"]))
    copy = tmp_path / "d"
    shutil.copytree(three, copy)
    (val,) = copy.glob("*/val/val.json")
    val.write_text("[]")
    with pytest.raises(ValueError, match=r"val\.json: the validation split 'val' has no samples"):
        check_training_batches(
            load_config(None, [*SMALL, f"data.root={copy}", "data.batch_size=2"])
        )
    (train,) = copy.glob("*/train/train.json")
    train.write_text("[]")
    with pytest.raises(ValueError, match=r"train\.json: the training split 'train' has no"):
        check_training_batches(
            load_config(None, [*SMALL, f"data.root={copy}", "data.batch_size=2"])
        )


def test_a_fit_that_writes_no_checkpoint_does_not_report_success(three, tmp_path, monkeypatch):
    import lightning as L

    monkeypatch.setattr(L.Trainer, "fit", lambda self, *a, **k: None)  # trains nothing
    out = tmp_path / "run"
    cfg = load_config(
        None, [*SMALL, f"data.root={three}", f"trainer.out_dir={out}", "data.batch_size=2"]
    )
    with pytest.raises(ValueError, match="training ended without writing a checkpoint"):
        fit(cfg, progress=False)


# ------------------------------------------------------------------ --resume
class _System:
    """Unpickling this runs ``touch PWNED`` in the working folder."""

    def __reduce__(self):
        return (os.system, ("touch PWNED",))


def _train_args(three, out, *extra):
    return ["train", *SMALL, f"data.root={three}", f"trainer.out_dir={out}", *extra]


def test_resume_from_a_file_that_is_no_checkpoint(three, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    cfg = load_config(
        None, [*SMALL, f"data.root={three}", f"trainer.out_dir={out}", "data.batch_size=2"]
    )
    text = tmp_path / "notacheckpoint.txt"
    text.write_text("this is not a checkpoint\n")
    empty = tmp_path / "empty.ckpt"
    empty.write_bytes(b"")
    cut = tmp_path / "cut.ckpt"
    torch.save({"x": torch.zeros(100)}, cut)
    cut.write_bytes(cut.read_bytes()[:200])
    other = tmp_path / "other.ckpt"
    torch.save({"state_dict": {}}, other)
    slim = tmp_path / "slim.pt"
    torch.save({"dad3d": {"config": {}}, "state_dict": {}}, slim)
    cases = [
        (text, r"not a dad3d training checkpoint \(not a file torch\.save wrote\)"),
        (empty, r"not a dad3d training checkpoint \(the file is empty"),
        (cut, r"not a dad3d training checkpoint \(a damaged or cut-short PyTorch file"),
        (other, r"not a dad3d training checkpoint \(no 'dad3d' entry"),
        (slim, r"not a dad3d training checkpoint \(no training state.*model\.init_from="),
        (tmp_path / "missing.ckpt", "no such file"),
        (tmp_path, "not a file"),
    ]
    for path, message in cases:
        with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: {message}"):
            fit(cfg, resume=str(path), progress=False)
    assert main([*_train_args(three, out, "data.batch_size=2"), "--resume", str(text)]) == 1
    err = capsys.readouterr().err
    assert f"dad3d train: error: {text}: not a dad3d training checkpoint" in err
    assert "105" not in err and "Traceback" not in err
    assert not (out / "checkpoints").exists()


def test_resume_refuses_a_code_running_file(three, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # where the pickle's command would create PWNED
    marker = tmp_path / "PWNED"
    evil = tmp_path / "evil.ckpt"
    torch.save({"dad3d": _System(), "state_dict": {}, "epoch": 0}, evil)
    plain = tmp_path / "evil.pkl"
    plain.write_bytes(pickle.dumps({"dad3d": _System()}))
    out = tmp_path / "run"
    cfg = load_config(
        None, [*SMALL, f"data.root={three}", f"trainer.out_dir={out}", "data.batch_size=2"]
    )
    for f in (evil, plain):
        with pytest.raises(
            ValueError, match=f"^{re.escape(str(f))}: not a dad3d training checkpoint.*refused"
        ):
            fit(cfg, resume=str(f), progress=False)
        assert main([*_train_args(three, out, "data.batch_size=2"), "--resume", str(f)]) == 1
        assert f"{f}: not a dad3d training checkpoint" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"posix\.system"):  # the code it names, not run
        fit(cfg, resume=str(evil), progress=False)
    assert not marker.exists()
    assert not (out / "checkpoints").exists()


def test_resume_continues_a_run_and_refuses_another_network(three, tmp_path):
    out = tmp_path / "run"
    base = [*SMALL, f"data.root={three}", f"trainer.out_dir={out}", "data.batch_size=2"]
    best = fit(load_config(None, base), progress=False)
    assert best.is_file()
    last = out / "checkpoints" / "last.ckpt"
    assert torch.load(last, weights_only=True)["epoch"] == 0
    other = load_config(None, [*base, "model.feature_size=16", "trainer.max_epochs=2"])
    with pytest.raises(
        ValueError, match=f"^{re.escape(str(last))}: its network differs from this config's"
    ):
        fit(other, resume=str(last), progress=False)
    again = fit(load_config(None, [*base, "trainer.max_epochs=2"]), resume=last, progress=False)
    assert again.is_file()
    assert torch.load(last, weights_only=True)["epoch"] == 1  # a second epoch ran
    assert json.loads((out / "config.json").read_text())["trainer"]["max_epochs"] == 2


# ------------------------------------------------------------------ output streams
def test_train_progress_goes_to_stderr_and_stdout_holds_the_result(three, tmp_path):
    """``dad3d train ... > log``: the bars stay on the terminal, stdout has the result."""
    import subprocess
    import sys

    out = tmp_path / "run"
    argv = [*_train_args(three, out, "data.batch_size=2")]
    run = subprocess.run(
        [sys.executable, "-m", "dad3dheads.cli.main", *argv],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines() == [
        f"best checkpoint: {out / 'checkpoints' / 'best.ckpt'}"
    ]
    assert "Epoch 0" in run.stderr  # Lightning's bar, on stderr
    assert "INFO" not in run.stderr and "GPU available" not in run.stderr  # quiet by default
