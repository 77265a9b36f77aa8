"""``dad3d benchmark score`` on hostile inputs (issue 24): a repeated id, ids the GT
does not know, absurd or non-finite numbers and bad ``--n`` / ``--workers`` values
are each reported with the file and what was expected; they never reach the tables."""

import json
import math

import numpy as np
import pytest

from dad3dheads.benchmark import (
    SubmissionError,
    load_ground_truth,
    load_submission,
    save_ground_truth_npz,
    save_submission_npz,
    score,
)
from dad3dheads.benchmark.report import summary
from dad3dheads.cli.main import main
from tests.benchmark.test_benchmark import make_gt, perfect


@pytest.fixture(scope="module")
def gt():
    return make_gt(3)


def _all_numbers(res):
    """Every number of the overall, subset and attribute tables."""
    yield from res.overall.values()
    for row in res.subsets.values():
        yield from row.values()
    for values in res.attributes.values():
        for row in values.values():
            yield from row.values()


# -- 1. a repeated id -------------------------------------------------------------------


def test_duplicate_gt_id_in_json_is_an_error(tmp_path, gt):
    entries = [g.to_json() for g in gt]
    entries.append(dict(entries[1]))
    path = tmp_path / "gt.json"
    path.write_text(json.dumps(entries))
    with pytest.raises(SubmissionError, match=r"gt\.json: .*duplicate id.*id1"):
        load_ground_truth(path)


def test_duplicate_gt_id_in_npz_is_an_error(tmp_path, gt):
    path = tmp_path / "gt.npz"
    save_ground_truth_npz([*gt, gt[2], gt[0]], path)
    with pytest.raises(SubmissionError, match=r"gt\.npz: .*duplicate id.*id0.*id2"):
        load_ground_truth(path)


def test_duplicate_submission_id_in_json_is_an_error(tmp_path, gt, topo):
    entry = json.dumps(perfect(gt[0], topo))
    path = tmp_path / "sub.json"
    # a JSON object may repeat a key: the parsers keep the last one silently
    path.write_text(f'{{"id0": {entry}, "id1": {entry}, "id0": {entry}}}')
    with pytest.raises(SubmissionError, match=r"sub\.json: .*duplicate id.*id0"):
        load_submission(path)
    path.write_text(f'{{"id0": {entry}, "id1": {entry}}}')  # a valid one still reads
    assert sorted(load_submission(path)) == ["id0", "id1"]


def test_duplicate_submission_id_in_npz_is_an_error(tmp_path, gt, topo):
    sub = {g.id: perfect(g, topo) for g in gt}
    path = tmp_path / "sub.npz"
    save_submission_npz(sub, path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["id"] = np.array(["id0", "id1", "id1"])
    np.savez(path, **arrays)
    with pytest.raises(SubmissionError, match=r"sub\.npz: .*duplicate id.*id1"):
        load_submission(path)


# -- 2. ids the ground truth does not know ----------------------------------------------


def test_unknown_submission_ids_are_reported(tmp_path, gt, topo):
    sub = {g.id: perfect(g, topo) for g in gt}
    sub["stray1"] = sub["stray0"] = perfect(gt[0], topo)
    res = score(gt, sub, topo)
    assert res.counts["unknown_ids"] == 2 and res.unknown == ["stray0", "stray1"]
    assert res.counts["scored"] == 3
    text = summary(res)
    assert "2 not in the ground truth" in text and "stray0, stray1" in text
    with pytest.raises(SubmissionError, match=r"not in the ground truth.*stray0, stray1"):
        score(gt, sub, topo, strict=True)


def test_unknown_ids_in_the_cli_summary_and_results(tmp_path, gt, topo, capsys):
    (tmp_path / "gt.json").write_text(json.dumps([g.to_json() for g in gt]))
    sub = {g.id: perfect(g, topo) for g in gt}
    sub["stray"] = perfect(gt[0], topo)
    (tmp_path / "sub.json").write_text(json.dumps(sub))
    args = ["benchmark", "score", "--gt", str(tmp_path / "gt.json")]
    args += ["--submission", str(tmp_path / "sub.json"), "--head-model", "open", "--workers", "1"]
    assert main([*args, "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "1 not in the ground truth" in out and "stray" in out
    res = json.loads((tmp_path / "r" / "results.json").read_text())
    assert res["counts"]["unknown_ids"] == 1 and res["unknown_ids"] == ["stray"]
    assert main([*args, "--strict"]) == 1
    err = capsys.readouterr().err
    assert "sub.json" in err and "stray" in err and "not in the ground truth" in err


# -- 3. non-finite results and absurd numbers --------------------------------------------


def _huge_vertices(e):
    e["N_landmarks_3d"] = (np.array(e["N_landmarks_3d"]) * 0 + 1e308).tolist()


def _huge_landmarks(e):
    e["68_landmarks_2d"] = (np.array(e["68_landmarks_2d"]) * 0 + 1e308).tolist()


def _huge_keypoints(e):
    e["7_landmarks_3d"] = (np.array(e["7_landmarks_3d"]) + 1e200).tolist()


def _one_huge_vertex(e):
    e["N_landmarks_3d"][10] = [1e300, -1e300, 1e300]


def _collapsed_keypoints(e):
    e["7_landmarks_3d"] = [[0.1, 0.2, 0.3]] * 7  # no scale to align: Procrustes divides by 0


@pytest.mark.parametrize(
    "spoil",
    [_huge_vertices, _huge_landmarks, _huge_keypoints, _one_huge_vertex, _collapsed_keypoints],
)
def test_absurd_or_non_finite_results_count_as_malformed(gt, topo, spoil):
    sub = {g.id: perfect(g, topo) for g in gt}
    spoil(sub["id1"])
    with np.errstate(all="ignore"):  # the numbers, not the warnings, are under test
        res = score(gt, sub, topo)
    assert res.counts["malformed"] == 1 and [m["id"] for m in res.malformed] == ["id1"]
    assert "[id1]" in res.malformed[0]["error"]
    assert res.counts["scored"] == 2 and [r["id"] for r in res.per_sample] == ["id0", "id2"]
    assert all(v is None or math.isfinite(v) for v in _all_numbers(res))
    assert res.overall["chamfer"] < 1e-9  # the two good samples only
    assert "malformed" in summary(res) and "[id1]" in summary(res)
    with pytest.raises(SubmissionError, match=r"\[id1\]"), np.errstate(all="ignore"):
        score(gt, sub, topo, strict=True)


def test_a_non_finite_metric_counts_as_malformed(gt, topo, monkeypatch):
    """Whatever makes a metric inf or NaN, it never reaches a mean."""
    import sys

    score_module = sys.modules["dad3dheads.benchmark.score"]  # the package exports score()
    sub = {g.id: perfect(g, topo) for g in gt}
    monkeypatch.setattr(score_module, "pose_error", lambda R, R_gt: math.inf)
    res = score(gt, sub, topo, source="sub.json")
    assert res.counts["malformed"] == 3 and res.overall["pose_error"] is None
    assert "sub.json [id0]: non-finite pose_error = inf" in res.malformed[0]["error"]


def test_a_degenerate_gt_entry_makes_its_sample_malformed(gt, topo):
    """GT vertices collapsed to a point: Chamfer has no scale (the published script
    would average the NaN in)."""
    sub = {g.id: perfect(g, topo) for g in gt}
    bad = make_gt(3)
    bad[1].vertices = bad[1].vertices * 0
    res = score(bad, sub, topo, source="sub.json")
    assert [m["id"] for m in res.malformed] == ["id1"]
    assert "non-finite chamfer = nan" in res.malformed[0]["error"]
    assert all(v is None or math.isfinite(v) for v in _all_numbers(res))


def test_a_non_finite_gt_in_npz_is_an_error(tmp_path, gt):
    bad = make_gt(2)
    bad[1].vertices = bad[1].vertices.copy()
    bad[1].vertices[5, 0] = np.inf
    save_ground_truth_npz(bad, tmp_path / "gt.npz")
    with pytest.raises(SubmissionError, match=r"gt\.npz \[id1\] vertices: .*NaN or inf"):
        load_ground_truth(tmp_path / "gt.npz")


def test_a_zero_area_gt_box_is_an_error(tmp_path, gt):
    entries = [g.to_json() for g in gt]
    entries[2]["bbox"] = [10, 10, 0, 50]  # NME divides by sqrt(w h)
    (tmp_path / "gt.json").write_text(json.dumps(entries))
    with pytest.raises(SubmissionError, match=r"gt\.json \[id2\] bbox: .*w, h > 0"):
        load_ground_truth(tmp_path / "gt.json")


# -- 4. --n and --workers ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("flag", "value"), [("--n", "0"), ("--n", "-3"), ("--workers", "0"), ("--workers", "-1")]
)
def test_n_and_workers_must_be_positive(tmp_path, gt, topo, capsys, flag, value):
    (tmp_path / "gt.json").write_text(json.dumps([g.to_json() for g in gt]))
    (tmp_path / "sub.json").write_text(json.dumps({g.id: perfect(g, topo) for g in gt}))
    args = ["benchmark", "score", "--gt", str(tmp_path / "gt.json")]
    args += ["--submission", str(tmp_path / "sub.json"), "--head-model", "open"]
    with pytest.raises(SystemExit) as exc:
        main([*args, flag, value])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}: must be at least 1, got '{value}'" in err


@pytest.mark.parametrize("kwargs", [{"n": 0}, {"n": -3}, {"workers": 0}, {"n": 10**6}])
def test_score_refuses_a_bad_n_or_workers(gt, topo, kwargs):
    sub = {g.id: perfect(g, topo) for g in gt}
    with pytest.raises(ValueError, match=f"{next(iter(kwargs))} must be"):
        score(gt, sub, topo, **kwargs)


def test_valid_n_still_scores(gt, topo):
    sub = {g.id: perfect(g, topo) for g in gt}
    res = score(gt, sub, topo, n=1, progress=True)
    assert res.overall["z1_accuracy"] == 1.0 and res.counts["malformed"] == 0


def test_no_progress_flag(tmp_path, gt, topo, capsys):
    (tmp_path / "gt.json").write_text(json.dumps([g.to_json() for g in gt]))
    (tmp_path / "sub.json").write_text(json.dumps({g.id: perfect(g, topo) for g in gt}))
    args = ["benchmark", "score", "--gt", str(tmp_path / "gt.json")]
    args += ["--submission", str(tmp_path / "sub.json"), "--head-model", "open"]
    assert main([*args, "--no-progress", "--workers", "1"]) == 0
    assert "score:" not in capsys.readouterr().err


@pytest.mark.parametrize("cut", [0.3, 0.7, 0.95])
def test_truncated_npz_files_are_named_errors(tmp_path, gt, topo, cut):
    """Issue 36, S9: a truncated .npz GT or submission crashed score with BadZipFile."""
    gt_path, sub_path = tmp_path / "gt.npz", tmp_path / "sub.npz"
    save_ground_truth_npz(list(gt), gt_path)
    save_submission_npz({g.id: perfect(g, topo) for g in gt}, sub_path)
    for path, load in ((gt_path, load_ground_truth), (sub_path, load_submission)):
        data = path.read_bytes()
        path.write_bytes(data[: int(len(data) * cut)])
        with pytest.raises(SubmissionError, match=rf"{path.name}: not a readable \.npz"):
            load(path)
