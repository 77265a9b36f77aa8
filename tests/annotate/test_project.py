"""``init_project``: content-named copies, re-runs that add only new photos, refusals that
name the file and write nothing, and pre-annotation (a stand-in network, and the shipped
one on the astronaut photo)."""

from __future__ import annotations

import hashlib
import json
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from dad3dheads.annotate import project as project_mod
from dad3dheads.annotate.project import Project, init_project
from dad3dheads.annotate.suggest import Suggester
from dad3dheads.errors import InputError

from .conftest import H, W, known_head, write_photos


def test_init_copies_photos_named_by_content(tmp_path):
    photos = write_photos(tmp_path / "photos", 2)
    report = init_project(tmp_path / "p", tmp_path / "photos", suggest=False)
    assert len(report.added) == 2
    meta = json.loads((tmp_path / "p" / "project.json").read_text())
    assert meta["head_model"] == "open" and meta["format_version"] == 1
    p = Project.open(tmp_path / "p")
    for row, src in zip(p.store.images(), photos, strict=True):
        sha = hashlib.sha256(src.read_bytes()).hexdigest()
        assert row.file == f"{sha[:16]}{src.suffix}" and row.sha256 == sha
        assert (row.width, row.height, row.original_name) == (W, H, src.name)
        assert p.image_path(row).read_bytes() == src.read_bytes()
    assert (tmp_path / "p" / "annotations.sqlite").is_file()


def test_rerun_adds_only_new_content(tmp_path):
    write_photos(tmp_path / "photos", 2)
    init_project(tmp_path / "p", tmp_path / "photos", suggest=False)
    extra = write_photos(tmp_path / "more", 3)  # a different folder: new content
    copy = tmp_path / "copy.png"
    copy.write_bytes((tmp_path / "photos" / "photo0.png").read_bytes())
    report = init_project(tmp_path / "p", [*extra, copy, tmp_path / "photos"], suggest=False)
    assert len(report.added) == 3 and report.already_present == 3
    assert len(Project.open(tmp_path / "p").store.images()) == 5


@pytest.mark.parametrize(
    "content, message",
    [
        (b"not an image at all", "cannot read as an image"),
        (b"\x89PNG\r\n\x1a\n" + b"\x00" * 40, "cannot read as an image"),
        ("tiny", "at least 16 a side"),
        ("gif", "a GIF image"),
    ],
)
def test_a_bad_photo_is_named_and_nothing_is_written(tmp_path, content, message):
    write_photos(tmp_path / "photos", 2)
    bad = tmp_path / "photos" / "bad.png"
    if content == "tiny":
        Image.new("RGB", (8, 40)).save(bad)
    elif content == "gif":
        Image.new("RGB", (40, 40)).save(bad, format="GIF")
    else:
        bad.write_bytes(content)
    with pytest.raises(InputError, match=message) as err:
        init_project(tmp_path / "p", tmp_path / "photos", suggest=False)
    assert "bad.png" in str(err.value)
    assert not (tmp_path / "p").exists()
    # adding to an existing project: it stays as it was
    write_photos(tmp_path / "good", 1)
    init_project(tmp_path / "p", tmp_path / "good", suggest=False)
    with pytest.raises(InputError, match=r"bad\.png"):
        init_project(tmp_path / "p", tmp_path / "photos", suggest=False)
    assert len(Project.open(tmp_path / "p").store.images()) == 1
    assert len(list((tmp_path / "p" / "images").iterdir())) == 1


def test_size_limits(tmp_path, monkeypatch):
    write_photos(tmp_path / "photos", 1)
    monkeypatch.setattr(project_mod, "MAX_IMAGE_BYTES", 100)
    with pytest.raises(InputError, match="bytes, more than the 100"):
        init_project(tmp_path / "p", tmp_path / "photos", suggest=False)
    monkeypatch.setattr(project_mod, "MAX_IMAGE_BYTES", 1 << 30)
    monkeypatch.setattr(project_mod, "MAX_IMAGE_PIXELS", 1000)
    with pytest.raises(InputError, match="more than the 1,000"):
        init_project(tmp_path / "p", tmp_path / "photos", suggest=False)


def test_refusals_of_paths_and_head_models(tmp_path):
    with pytest.raises(InputError, match="no such file or folder"):
        init_project(tmp_path / "p", tmp_path / "nowhere", suggest=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="holds no images"):
        init_project(tmp_path / "p", tmp_path / "empty", suggest=False)
    other = tmp_path / "other"
    other.mkdir()
    (other / "x.txt").write_text("x")
    write_photos(tmp_path / "photos", 1)
    with pytest.raises(InputError, match="not an annotation project"):
        init_project(other, tmp_path / "photos", suggest=False)
    init_project(tmp_path / "p", tmp_path / "photos", suggest=False)
    with pytest.raises(InputError, match="head model is 'open'"):
        init_project(tmp_path / "p", tmp_path / "photos", head_model="npz:x.npz", suggest=False)
    with pytest.raises(InputError, match="not an annotation project"):
        Project.open(tmp_path)


class _FakePredictor:
    """The network's interface, answering with a known head's 68 landmarks (or none)."""

    def __init__(self, landmarks):
        self.landmarks = landmarks

    def predict(self, image):
        if self.landmarks is None:
            return SimpleNamespace(heads=[])
        weak = SimpleNamespace(score=0.5, landmarks_68=self.landmarks + 30, bbox=(0, 0, 9, 9))
        best = SimpleNamespace(score=0.99, landmarks_68=self.landmarks, bbox=(1, 2, 3, 4))
        return SimpleNamespace(heads=[weak, best])


def test_suggestions_give_pins_and_a_prior(tmp_path, monkeypatch, head):
    truth = known_head(head, yaw_deg=15)
    lm = head.fitter.landmarks_68(truth)
    monkeypatch.setattr(Suggester, "_load", lambda self: _FakePredictor(lm))
    write_photos(tmp_path / "photos", 1)
    report = init_project(tmp_path / "p", tmp_path / "photos", suggest=True)
    assert (report.suggested, report.no_face) == (1, 0)
    s = Project.open(tmp_path / "p").store.suggestion(1)
    assert s["score"] == 0.99 and s["bbox"] == [1, 2, 3, 4]
    emb = head.assets.landmarks_68
    assert [p["face"] for p in s["pins"]] == emb.face_index.tolist()
    np.testing.assert_allclose([p["bary"] for p in s["pins"]], emb.barycentric)
    # the prior is the head fitted to the landmarks: its landmarks meet them
    np.testing.assert_allclose(s["fit"]["landmarks_68"], lm, atol=1.0)
    np.testing.assert_allclose(s["landmarks_68"], lm, atol=1e-3)  # the network's, kept
    # the pins lie on the prior's pixels (issue 38, 1: accepting one must not move the head)
    pins = [[p["x"], p["y"]] for p in s["pins"]]
    np.testing.assert_allclose(pins, s["fit"]["landmarks_68"], atol=1e-3)
    prior = head.prior(s, W, H)
    angle = np.arccos(np.clip((np.trace(prior.rotation.T @ truth.rotation) - 1) / 2, -1, 1))
    assert np.degrees(angle) < 5


def test_no_face_gives_the_start_pose(tmp_path, monkeypatch, head):
    monkeypatch.setattr(Suggester, "_load", lambda self: _FakePredictor(None))
    write_photos(tmp_path / "photos", 1)
    report = init_project(tmp_path / "p", tmp_path / "photos", suggest=True)
    assert report.no_face == 1
    s = Project.open(tmp_path / "p").store.suggestion(1)
    assert s["landmarks_68"] is None and s["pins"] == []
    start = head.fitter.initial(W, H)
    np.testing.assert_allclose(s["fit"]["translation"], start.translation)


def test_the_shipped_network_pre_annotates_a_face(tmp_path):
    from skimage import data

    Image.fromarray(data.astronaut()).save(tmp_path / "astronaut.png")
    report = init_project(tmp_path / "p", [tmp_path / "astronaut.png"], suggest=True)
    assert (report.suggested, report.no_face) == (1, 0)
    s = Project.open(tmp_path / "p").store.suggestion(1)
    lm = np.asarray(s["landmarks_68"])
    assert lm.shape == (68, 2) and len(s["pins"]) == 68
    # the astronaut's face lies in the image's upper middle
    assert 150 < lm[:, 0].mean() < 300 and 50 < lm[:, 1].mean() < 250
    assert s["fit"]["rms_px"] < 10
