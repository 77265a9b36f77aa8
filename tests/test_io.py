"""dad3dheads.io's writers: a file or folder appears whole or not at all, and no temporary
name is left behind."""

import os
import stat
import sys
from pathlib import Path

import pytest

from dad3dheads import io


class WriteError(Exception):
    pass


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_an_error_mid_write_leaves_the_old_file_and_no_temporary_file(tmp_path):
    path = tmp_path / "out.json"
    path.write_bytes(b"old")
    with pytest.raises(WriteError), io.atomic_path(path) as tmp:
        assert tmp.parent == tmp_path and tmp.exists() and tmp != path
        tmp.write_bytes(b"half")
        raise WriteError
    assert path.read_bytes() == b"old"
    assert _leftovers(tmp_path) == []


def test_a_clean_write_replaces_the_file_with_the_umasks_mode(tmp_path):
    path = tmp_path / "sub" / "out.png"  # the folder is made
    old = os.umask(0o022)
    try:
        with io.atomic_path(path) as tmp:
            assert tmp.suffix == ".png"  # writers that read the format from the name
            tmp.write_bytes(b"new")
    finally:
        os.umask(old)
    assert path.read_bytes() == b"new"
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # not tempfile's 0600
    assert _leftovers(path.parent) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/fd")
def test_commit_fsyncs_the_file_then_the_folder(tmp_path, monkeypatch):
    synced: list[str] = []
    real = os.fsync

    def record(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(io.os, "fsync", record)
    path = tmp_path / "a.bin"
    with io.atomic_path(path) as tmp:
        tmp.write_bytes(b"x")
    assert synced == [str(tmp), str(tmp_path)]


def test_a_failed_rename_leaves_no_temporary_file(tmp_path, monkeypatch):
    path = tmp_path / "a.bin"
    path.write_bytes(b"old")

    def fail(src: object, dst: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(io.os, "replace", fail)
    with pytest.raises(OSError), io.atomic_path(path) as tmp:
        tmp.write_bytes(b"new")
    assert path.read_bytes() == b"old" and _leftovers(tmp_path) == []


def test_atomic_write_bytes_goes_through_atomic_path(tmp_path):
    io.atomic_write_bytes(tmp_path / "x" / "y.txt", b"abc")
    io.atomic_write_json(tmp_path / "z.json", {"a": 1})
    assert (tmp_path / "x" / "y.txt").read_bytes() == b"abc"
    assert (tmp_path / "z.json").read_text() == '{"a":1}'
    assert _leftovers(tmp_path) == [] and _leftovers(tmp_path / "x") == []


def test_a_staged_folder_appears_whole_or_not_at_all(tmp_path):
    path = tmp_path / "meshes"
    with pytest.raises(WriteError), io.staged_dir(path) as tmp:
        (tmp / "0.obj").write_text("v 0 0 0\n")
        raise WriteError
    assert not path.exists() and _leftovers(tmp_path) == []

    with io.staged_dir(path) as tmp:
        (tmp / "0.obj").write_text("first")
        (tmp / "deep").mkdir()
        (tmp / "deep" / "1.obj").write_text("first")
    assert (path / "0.obj").read_text() == "first" and (path / "deep" / "1.obj").exists()

    with pytest.raises(WriteError), io.staged_dir(path) as tmp:
        (tmp / "0.obj").write_text("second")
        raise WriteError
    assert sorted(p.name for p in path.iterdir()) == ["0.obj", "deep"]  # the old one, whole
    assert (path / "0.obj").read_text() == "first"

    with io.staged_dir(path) as tmp:
        (tmp / "2.obj").write_text("second")
    assert sorted(p.name for p in path.iterdir()) == ["2.obj"]  # replaced, not merged
    assert _leftovers(tmp_path) == []


def test_a_staged_folder_that_fails_to_move_in_keeps_the_old_one(tmp_path, monkeypatch):
    path = tmp_path / "project"
    path.mkdir()
    (path / "keep").write_text("old")

    def fail(src: object, dst: object) -> None:
        raise OSError(18, "Invalid cross-device link")

    with pytest.raises(OSError), io.staged_dir(path) as tmp:
        (tmp / "new").write_text("new")
        monkeypatch.setattr(io.os, "rename", fail)
    monkeypatch.undo()
    assert sorted(p.name for p in path.iterdir()) == ["keep"]
    assert _leftovers(tmp_path) == []


def test_a_staged_folder_without_replace_takes_only_an_empty_folders_place(tmp_path):
    path = tmp_path / "project"
    path.mkdir()
    (path / "theirs").write_text("x")
    with pytest.raises(OSError), io.staged_dir(path, replace=False) as tmp:
        (tmp / "project.json").write_text("{}")
    assert [p.name for p in path.iterdir()] == ["theirs"] and _leftovers(tmp_path) == []
    (path / "theirs").unlink()
    with io.staged_dir(path, replace=False) as tmp:
        (tmp / "project.json").write_text("{}")
    assert [p.name for p in path.iterdir()] == ["project.json"] and _leftovers(tmp_path) == []


def test_staged_files_move_in_together_or_not_at_all(tmp_path):
    (tmp_path / "a.json").write_text("old")
    with pytest.raises(WriteError), io.staged_files(tmp_path) as tmp:
        (tmp / "a.json").write_text("new")
        (tmp / "a_0.obj").write_text("new")
        raise WriteError
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]
    assert (tmp_path / "a.json").read_text() == "old"
    with io.staged_files(tmp_path) as tmp:
        (tmp / "a.json").write_text("new")
        (tmp / "a_0.obj").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "a_0.obj"]
    assert (tmp_path / "a.json").read_text() == "new"


def test_collect_images_walks_folders_once_and_names_what_is_missing(tmp_path):
    from dad3dheads.errors import InputError
    from dad3dheads.io import collect_images

    d = tmp_path / "photos"
    d.mkdir()
    for name in ("b.JPG", "a.png", "._a.png", "notes.txt"):
        (d / name).write_bytes(b"x")
    (d / "sub.jpg").mkdir()  # a folder with an image's name is not an image
    got = collect_images([d, d / "a.png", str(d / "b.JPG")])
    assert [f.name for f in got] == ["a.png", "b.JPG"]  # sorted, hidden left out, each once
    assert collect_images(d / "notes.txt") == [d / "notes.txt"]  # a file named is taken
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="empty: folder holds no images"):
        collect_images([tmp_path / "empty"])
    with pytest.raises(InputError, match="nope: no such file or folder"):
        collect_images([d, tmp_path / "nope"])
    with pytest.raises(InputError, match="no images given"):
        collect_images([])
