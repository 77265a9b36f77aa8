"""``F_Q`` on a constructed label set with a hand-computed value, and on a project's tracks
(both labelling modes), and ``dad3d annotate quality``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dad3dheads.annotate.project import Project
from dad3dheads.annotate.quality import annotation_quality, project_quality
from dad3dheads.annotate.service import AnnotationService
from dad3dheads.cli.main import main

from .conftest import known_head, pins_of


def _square(size: float) -> np.ndarray:
    """68 points spread over the box [0, size] x [0, size] (corners included)."""
    t = np.linspace(0, size, 17)
    return np.concatenate(
        [np.c_[t, 0 * t], np.c_[t, 0 * t + size], np.c_[0 * t, t], np.c_[0 * t + size, t]]
    )


def _d(dx: float, dy: float) -> np.ndarray:
    return np.array([dx, dy], np.float64)


def test_fq_matches_a_hand_computed_value():
    P = _square(30.0)
    labels = {
        # three labellers: d(a,b) = 2, d(a,c) = d(b,c) = sqrt(5); the mean labelling is P
        # shifted by (0, 2/3), its box 30 x 30, so d_n = 30
        "img1": {"a": P + _d(1, 0), "b": P - _d(1, 0), "c": P + _d(0, 2)},
        # two labellers 5 px apart on a 60 x 60 face: 5 / 60
        "img2": {"x": 2 * P, "y": 2 * P + _d(3, 4)},
        "img3": {"solo": P},  # one labelling: not counted
    }
    r = annotation_quality(labels)
    v1 = (2 + 2 * math.sqrt(5)) / 3 / 30
    v2 = 5 / 60
    assert r.images["img1"].value == pytest.approx(v1)
    assert r.images["img2"].value == pytest.approx(v2)
    assert r.fq == pytest.approx((v1 + v2) / 2)
    assert (r.num_images, r.single) == (2, 1)
    # a and b lie (2 + sqrt 5) / 2 from the others, c sqrt 5: a and b tie, so undecided
    # (issue 38, 13: the tie was reported as "a is best", by name)
    assert r.images["img1"].best is None and r.images["img1"].d_n == pytest.approx(30)
    assert r.images["img1"].annotators == ["a", "b", "c"]
    assert r.images["img2"].best is None  # two labellers always tie


def test_missing_points_are_left_out():
    P = _square(40.0)
    Q = P + _d(0, 4)
    Q[:10] = np.nan
    r = annotation_quality({"i": {"a": P, "b": Q}})
    # the pair's mean over the 58 shared points is 4; the mean labelling has P's first 10
    # points (y = 0) and the others shifted by (0, 2): its box is 40 x 42
    assert r.images["i"].value == pytest.approx(4 / math.sqrt(40 * 42))
    assert annotation_quality({}).fq is None
    empty = annotation_quality({"i": {"a": P, "b": np.full((68, 2), np.nan)}})
    assert empty.fq is None and empty.single == 1


def test_project_quality_per_mode_and_the_cli(project, head, capsys):
    s = AnnotationService(Project.open(project))
    truth = known_head(head)
    lm = head.fitter.landmarks_68(truth)
    for k, track in enumerate(["ann1", "ann2"]):
        s.put_pins(1, track, pins_of(head, truth, 20, seed=k, noise=1.0), 0, track)
        pts = (lm + np.random.default_rng(k).normal(0, 1.5, lm.shape)).tolist()
        s.put_points(2, track, pts, 0, track)
    s.put_pins(3, "ann1", pins_of(head, truth, 10), 0, "ann1")  # one labeller only
    reports = project_quality(Project.open(project))
    pins, points = reports["pins"], reports["points68"]
    assert pins.num_images == 1 and pins.single == 1 and points.num_images == 1
    assert 0 < pins.fq < 0.05 and 0 < points.fq < 0.05
    assert project_quality(Project.open(project), only_done=True)["pins"].fq is None
    assert main(["annotate", "quality", str(project)]) == 0
    out = capsys.readouterr().out
    assert "pins: F_Q" in out and "points68: F_Q" in out
    assert main(["annotate", "quality", str(project), "--json", "--track", "ann1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["pins"]["fq"] is None and data["pins"]["single_labelled_images"] == 2


def test_unknown_tracks_and_degenerate_labellings_are_said(project, head, capsys):
    """Issue 36, M11: --track nobody was silently ignored, and labellings that share no
    point were reported as "no image in >= 2 tracks"."""
    from dad3dheads.annotate.quality import annotation_quality

    s = AnnotationService(Project.open(project))
    truth = known_head(head)
    s.put_pins(1, "ann1", pins_of(head, truth, 10), 0, "ann1")
    assert main(["annotate", "quality", str(project), "--track", "nobody"]) == 1
    err = capsys.readouterr().err
    assert "no track named 'nobody'" in err and "ann1" in err
    a = np.full((68, 2), np.nan)
    b = np.full((68, 2), np.nan)
    a[:34], b[34:] = 10.0, 20.0  # two labellings with no point in common
    r = annotation_quality({"img.png": {"x": a, "y": b}})
    assert r.fq is None and r.degenerate == 1 and r.single == 0
    assert "share no point or span no area" in r.why_none()


def test_the_best_sample_is_named_only_when_one_is_closest():
    """Issue 38, 13: with 2 labellers the "best" was the first name, printed as a finding."""
    P = _square(30.0)
    r = annotation_quality({"i": {"a": P + _d(1, 0), "b": P + _d(-1, 0), "c": P + _d(0, 0.5)}})
    # c lies 1.118 from each of a and b; a and b are 2 apart: c is the one closest
    assert r.images["i"].best == "c"
    two = annotation_quality({"i": {"x": P, "y": P + _d(3, 4)}}).images["i"]
    assert two.best is None and two.to_json()["best_undecided"] is True


def test_quality_names_images_and_flags_labellings_left_at_the_suggestion(
    project, head, capsys, monkeypatch
):
    """Issue 38, 13: quality named images by their hash, and two labellers who both kept
    the suggestion unmoved read as perfect agreement."""
    from dad3dheads.annotate.suggest import Suggester

    from .test_project import _FakePredictor

    truth = known_head(head)
    lm = head.fitter.landmarks_68(truth)
    monkeypatch.setattr(Suggester, "_load", lambda self: _FakePredictor(lm + 2.0))
    s = AnnotationService(Project.open(project))
    (sug,) = s.suggest(1, "main")["suggestions"]
    s.suggest(3, "main")
    for track in ("ann1", "ann2"):  # both accept the 68 suggested pins as they are
        s.put_pins(1, track, sug["pins"], 0, track)
    s.put_pins(2, "ann1", pins_of(head, truth, 20, seed=1, noise=1.0), 0, "ann1")
    s.put_pins(2, "ann2", sug["pins"][:10] + pins_of(head, truth, 10, seed=2), 0, "ann2")
    # the 68-point mode: one places the network's points, the other moves them
    s.put_points(3, "ann1", (lm + 2.0).tolist(), 0, "ann1")
    s.put_points(3, "ann2", (lm + 2.0 + np.eye(68, 2) * 3).tolist(), 0, "ann2")
    rows = {r.id: r for r in Project.open(project).store.images()}
    reports = project_quality(Project.open(project))
    pins = reports["pins"]
    one, two = rows[1].original_name, rows[2].original_name
    assert set(pins.images) == {one, two}  # photo0.png, photo1.jpg: not the hashed names
    assert pins.images[one].file == rows[1].file
    assert pins.images[one].value == pytest.approx(0, abs=1e-9)
    assert pins.images[one].unmoved == ["ann1", "ann2"] and pins.images[two].unmoved == []
    assert pins.num_unmoved == 2
    assert reports["points68"].images[rows[3].original_name].unmoved == ["ann1"]
    assert main(["annotate", "quality", str(project)]) == 0
    out = capsys.readouterr().out
    assert f"  {one}: F_Q 0.0000, ann1, ann2; best undecided (a tie)" in out
    assert "never moved from the suggestion: ann1, ann2" in out
    assert "warning: 2 labelling(s) never moved from the suggestion" in out
    assert rows[1].file not in out
    assert main(["annotate", "quality", str(project), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["pins"]["unmoved_labellings"] == 2
    assert data["pins"]["images"][one]["best"] is None


def test_images_sharing_a_name_are_told_apart():
    from types import SimpleNamespace

    from dad3dheads.annotate.quality import image_names

    rows = [
        SimpleNamespace(id=1, original_name="a.jpg", file="111.jpg"),
        SimpleNamespace(id=2, original_name="a.jpg", file="222.jpg"),
        SimpleNamespace(id=3, original_name="b.png", file="333.png"),
    ]
    assert image_names(rows) == {1: "a.jpg (111.jpg)", 2: "a.jpg (222.jpg)", 3: "b.png"}
