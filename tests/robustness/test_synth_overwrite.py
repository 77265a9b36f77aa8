"""``dad3d synth`` never leaves a broken dataset (issue 24).

An interrupted ``--overwrite`` used to keep the old split file over half-replaced
images (``dataset check`` then failed on every sample); bad arguments such as
``--size 0 0`` crashed after creating the folder. Now samples go to a partial folder
inside the dataset and each split is swapped in whole once complete, and every
argument is checked before anything is written.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from dad3dheads.cli import synth_cmd
from dad3dheads.cli.main import main
from dad3dheads.data import check_dataset, read_split
from dad3dheads.data.writer import PARTIAL_DIR, PARTIAL_MARKER, StagedSplits
from dad3dheads.synth import SynthConfig, generate, synthesize

OLD = SynthConfig(width=96, height=96, antialias=1)  # seed 0, as the CLI's default
OLD_COUNTS = {"train": 4, "val": 2}
NEW_ARGS = ["--size", "64", "64", "--antialias", "1", "--no-progress"]
#: the CLI in a child that takes SIGINT as Ctrl-C even where it was started ignoring it
CHILD = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from dad3dheads.cli.main import main; sys.exit(main(sys.argv[1:]))"
)


@pytest.fixture(scope="module")
def old_dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("old") / "d"
    synthesize(root, OLD_COUNTS, OLD, progress=False)
    return root


@pytest.fixture
def root(old_dataset, tmp_path) -> Path:
    """A fresh copy of the old dataset (train 4 and val 2 at 96 x 96)."""
    copy = tmp_path / "d"
    shutil.copytree(old_dataset, copy)
    return copy


def _files(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _new_pngs(dataset: Path, before: dict[str, int]) -> int:
    """PNG files written since ``before`` (relative path -> mtime), wherever they went."""
    n = 0
    for p in dataset.rglob("*.png"):
        try:
            mtime = p.stat().st_mtime_ns
        except FileNotFoundError:
            continue
        if before.get(p.relative_to(dataset).as_posix()) != mtime:
            n += 1
    return n


def _start_overwrite(root: Path, n: int = 200) -> tuple[subprocess.Popen[bytes], Path]:
    """``dad3d synth --overwrite`` of ``n`` train samples in a child, once it has
    written a few of them (polled, not slept for)."""
    dataset = root / "DAD-3DHeadsDataset"
    before = {
        p.relative_to(dataset).as_posix(): p.stat().st_mtime_ns for p in dataset.rglob("*.png")
    }
    cmd = [sys.executable, "-c", CHILD, "synth", "--out", str(root), "--train", str(n)]
    child = subprocess.Popen(
        [*cmd, *NEW_ARGS, "--overwrite"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 120
    while _new_pngs(dataset, before) < 3:
        if child.poll() is not None:
            _, err = child.communicate()
            pytest.fail(f"synth ended before it was interrupted: {err.decode()[-2000:]}")
        if time.monotonic() > deadline:
            child.kill()
            pytest.fail("synth wrote no sample in 120 s")
        time.sleep(0.05)
    return child, dataset


def test_interrupted_overwrite_leaves_the_old_dataset_intact(root):
    before = _files(root)
    child, dataset = _start_overwrite(root)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130, err.decode()[-2000:]
    assert "interrupted" in err.decode() and "Traceback" not in err.decode()
    assert check_dataset(root) == ([], OLD_COUNTS)
    assert _files(root) == before  # byte for byte, val included
    assert not (dataset / PARTIAL_DIR).exists()  # the partial output was removed
    # a rerun works
    assert main(["synth", "--out", str(root), "--train", "3", *NEW_ARGS, "--overwrite"]) == 0
    assert check_dataset(root) == ([], {"train": 3, "val": 2})


def test_a_killed_overwrite_is_marked_and_the_next_run_cleans_it(root, capsys):
    before = _files(root)
    child, dataset = _start_overwrite(root)
    child.kill()  # no chance to clean up
    child.communicate(timeout=60)
    assert check_dataset(root) == ([], OLD_COUNTS)
    partial = dataset / PARTIAL_DIR
    assert "INCOMPLETE" in (partial / PARTIAL_MARKER).read_text()
    assert {k: v for k, v in _files(root).items() if PARTIAL_DIR not in k} == before
    # without --overwrite the old split is still refused, and the leftovers stay
    assert main(["synth", "--out", str(root), "--train", "3", *NEW_ARGS]) == 1
    assert "train.json" in capsys.readouterr().err and partial.exists()
    assert main(["synth", "--out", str(root), "--train", "3", *NEW_ARGS, "--overwrite"]) == 0
    assert not partial.exists()
    assert check_dataset(root) == ([], {"train": 3, "val": 2})


def test_a_completed_overwrite_replaces_the_split_whole(root, capsys):
    dataset = root / "DAD-3DHeadsDataset"
    val = _files(dataset / "val")
    assert main(["synth", "--out", str(root), "--train", "3", *NEW_ARGS, "--overwrite"]) == 0
    assert capsys.readouterr().out.count("wrote") == 1
    assert check_dataset(root) == ([], {"train": 3, "val": 2})
    ids = [f"train_0000_{i:06d}" for i in range(3)]
    assert sorted(_files(dataset / "train")) == sorted(
        ["train.json"] + [f"images/{i}.png" for i in ids] + [f"annotations/{i}.json" for i in ids]
    )
    assert [r.item_id for r in read_split(root, "train")] == ids
    assert sorted(p.name for p in dataset.iterdir()) == ["train", "val"]  # no leftovers
    assert _files(dataset / "val") == val  # the other split untouched


def test_a_linked_split_is_replaced_and_what_it_linked_to_is_left_alone(root, tmp_path):
    """docs/experiments.md links one dataset's val into another."""
    other = tmp_path / "other"
    synthesize(
        other, {"val": 2}, SynthConfig(width=64, height=64, seed=3, antialias=1), progress=False
    )
    linked = root / "DAD-3DHeadsDataset" / "val"
    shutil.rmtree(linked)
    linked.symlink_to(other / "DAD-3DHeadsDataset" / "val")
    theirs = _files(other)
    assert main(["synth", "--out", str(root), "--val", "3", *NEW_ARGS, "--overwrite"]) == 0
    assert _files(other) == theirs
    assert not linked.is_symlink() and check_dataset(root) == ([], {"train": 4, "val": 3})


def test_existing_splits_are_refused_naming_each(root, capsys):
    before = _files(root)
    assert main(["synth", "--out", str(root), "--train", "2", "--val", "2", *NEW_ARGS]) == 1
    err = capsys.readouterr().err
    assert err.startswith("dad3d synth: error: ")
    assert "train.json" in err and "val.json" in err and "--overwrite" in err
    assert _files(root) == before
    # a new split beside them is fine, and leaves them alone
    assert main(["synth", "--out", str(root), "--test", "2", *NEW_ARGS]) == 0
    assert check_dataset(root) == ([], {**OLD_COUNTS, "test": 2})
    assert {k: v for k, v in _files(root).items() if "/test/" not in k} == before


def test_a_run_killed_in_the_middle_of_its_swap_gets_the_old_split_back(root):
    """Between moving the old split aside and the new one in (signals are held there,
    but a power cut is not): the next run puts the old one back first."""
    dataset = root / "DAD-3DHeadsDataset"
    before = _files(root)
    partial = dataset / PARTIAL_DIR
    (partial / "old").mkdir(parents=True)
    (dataset / "train").rename(partial / "old" / "train")
    (partial / PARTIAL_MARKER).write_text("INCOMPLETE\nowner: host=elsewhere pid=1\n")
    with pytest.raises(ValueError, match=r"train\.json.*already exists"):
        synthesize(
            root, {"train": 2}, SynthConfig(width=64, height=64, antialias=1), progress=False
        )
    assert {k: v for k, v in _files(root).items() if PARTIAL_DIR not in k} == before


def test_a_ctrl_c_during_the_swap_waits_for_its_end(root, monkeypatch):
    """SIGINT / SIGTERM are held while the split folders are renamed: never half a swap,
    whichever thread the signal reaches (torch and tqdm start threads of their own)."""
    real_rename = os.rename
    idle = threading.Event()
    other = threading.Thread(target=idle.wait, daemon=True)
    other.start()

    def rename(src, dst):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C at each rename
        real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    # Python's own Ctrl-C handler, whatever started this process: a shell's background job
    # inherits SIGINT ignored, and an ignored signal raises nothing (CI started with `&`)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    cfg = SynthConfig(width=64, height=64, antialias=1)
    try:
        with pytest.raises(KeyboardInterrupt):
            synthesize(root, {"train": 2}, cfg, overwrite=True, progress=False)
    finally:
        signal.signal(signal.SIGINT, previous)
    monkeypatch.undo()
    idle.set()
    assert check_dataset(root) == ([], {"train": 2, "val": 2})  # the new split, whole
    assert not (root / "DAD-3DHeadsDataset" / PARTIAL_DIR).exists()


def test_a_running_writer_is_not_disturbed(root):
    partial = root / "DAD-3DHeadsDataset" / PARTIAL_DIR
    partial.mkdir()
    owner = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (partial / PARTIAL_MARKER).write_text(
            f"owner: host={socket.gethostname()} pid={owner.pid}\n"
        )
        staged = StagedSplits(root, ["train"], overwrite=True)
        with pytest.raises(ValueError, match=rf"another run \(pid {owner.pid}\)"):
            staged.begin()
        assert (partial / PARTIAL_MARKER).exists()
    finally:
        owner.kill()
        owner.wait()


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["--size", "0", "0"], "--size"),
        (["--size", "16", "64"], "--size"),
        (["--size", "64", "100000"], "--size"),
        (["--size", "64", "x"], "--size"),
        (["--train", "-1"], "--train"),
        (["--val", "-3"], "--val"),
        (["--workers", "0"], "--workers"),
        (["--antialias", "0"], "--antialias"),
        (["--antialias", "100"], "--antialias"),
        (["--seed", "-1"], "--seed"),
    ],
)
def test_bad_arguments_are_refused_before_anything_is_written(tmp_path, capsys, args, flag):
    out = tmp_path / "new"
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--out", str(out), "--train", "2", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"dad3d synth: error: argument {flag}" in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--size", "4096", "4096", "--antialias", "4"], "--antialias"),
        (["--train", "0"], "nothing to do"),
        (["--head-model", "npz:/nonexistent/model.npz"], "model.npz"),
    ],
)
def test_bad_combinations_are_refused_before_anything_is_written(tmp_path, capsys, args, message):
    out = tmp_path / "new"
    assert main(["synth", "--out", str(out), "--train", "1", *args, "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("dad3d synth: error: ") and message in err
    assert not out.exists()


@pytest.mark.parametrize(
    "kw",
    [
        {"width": 0},
        {"height": 31},
        {"width": 5000},
        {"width": 64.5},
        {"antialias": 0},
        {"antialias": 9},
        {"width": 4096, "height": 64, "antialias": 4},
        {"seed": -1},
        {"style": "cartoon"},
        {"head_model": ""},
    ],
)
def test_synth_config_refuses_values_out_of_range(kw):
    with pytest.raises(ValueError, match="SynthConfig"):
        SynthConfig(**kw)


@pytest.mark.parametrize(
    ("counts", "workers"), [({"train": -1}, 1), ({"train": 2.5}, 1), ({"train": 2}, 0)]
)
def test_synthesize_refuses_bad_counts_and_workers(tmp_path, counts, workers):
    with pytest.raises(ValueError):
        synthesize(tmp_path / "new", counts, OLD, workers=workers, progress=False)
    assert not (tmp_path / "new").exists()


def test_the_cli_limits_are_the_configs():
    for name in ("MIN_SIZE", "MAX_SIZE", "MAX_ANTIALIAS", "MAX_RENDER_SIDE"):
        assert getattr(synth_cmd, name) == getattr(generate, name), name


def test_the_progress_bar_goes_to_stderr(tmp_path, capfd, monkeypatch):
    import sys

    out = tmp_path / "new"
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # bars are for terminals
    assert (
        main(["synth", "--out", str(out), "--train", "2", "--size", "64", "64", "--antialias", "1"])
        == 0
    )
    captured = capfd.readouterr()
    assert captured.out.splitlines() == [
        f"wrote {out / 'DAD-3DHeadsDataset/train/train.json'} (2 samples)"
    ]
    assert "synth" in captured.err and "2/2" in captured.err
    assert json.loads((out / "DAD-3DHeadsDataset/train/train.json").read_text())
    assert not os.path.lexists(out / "DAD-3DHeadsDataset" / PARTIAL_DIR)
    # not a terminal (a log file): no bar, no carriage-return lines
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)
    argv = ["synth", "--out", str(tmp_path / "other"), "--val", "2", "--size", "64", "64"]
    assert main([*argv, "--antialias", "1"]) == 0
    assert "2/2" not in capfd.readouterr().err
