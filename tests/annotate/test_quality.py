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
    # a and b lie (2 + sqrt 5) / 2 from the others, c sqrt 5: a (then b by name) is best
    assert r.images["img1"].best == "a" and r.images["img1"].d_n == pytest.approx(30)
    assert r.images["img1"].annotators == ["a", "b", "c"]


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
