"""Reading the benchmark's JSON files: one orjson parse with the cyclic GC paused, the
prediction fields as float64 arrays (bit for bit ``np.asarray``), every bad file's message
naming it, and scores bit for bit those of the parsed lists."""

import gc
import json

import numpy as np
import pytest

from dad3dheads.benchmark import SubmissionError, load_ground_truth, load_submission, score
from dad3dheads.benchmark.filechecks import as_float64, gc_paused
from tests.benchmark.test_benchmark import make_gt, perfect


def _noisy(gt, topo, seed=0):
    rng = np.random.default_rng(seed)
    sub = {}
    for g in gt:
        e = perfect(g, topo)
        v = np.array(e["N_landmarks_3d"]) + rng.normal(0, 0.003, (topo.num_vertices, 3))
        e["N_landmarks_3d"] = v.tolist()
        e["7_landmarks_3d"] = (topo.keypoints7(v) + rng.normal(0, 0.002, (7, 3))).tolist()
        e["68_landmarks_2d"] = (np.array(e["68_landmarks_2d"]) + rng.normal(0, 2, (68, 2))).tolist()
        sub[g.id] = e
    return sub


def test_gc_paused_restores_the_collector():
    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with gc_paused():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


def _as_asarray(value):
    """``np.asarray(value, dtype=np.float64)``: its array, or the kind of error it raises."""
    try:
        return np.asarray(value, dtype=np.float64)
    except Exception as exc:
        return type(exc)


_ODD = ["1_0", " 1.5 ", "nan", "-inf", "0x10", "1e400", "", True, None, 2**64, -0.0, 5e-324]


@pytest.mark.parametrize(
    "value",
    [
        [[0.1, -2.5, 3e300]] * 5,
        [[1, 2], [3, 4]],
        *([[1.0, odd, 3.0], [4.0, 5.0, 6.0]] for odd in _ODD),
        ["123", "456"],  # strings of one length: numbers, not rows
        [[1.0, 2.0], [3.0]],  # ragged
        [[[1.0], [2.0]], [[3.0], [4.0]]],  # deeper
        [[1.0, [2.0]], [3.0, 4.0]],
        [[1.0, {"a": 1}], [3.0, 4.0]],
        [[], []],
        [],
        [1.0, 2.0],
        "1.5",
    ],
)
def test_as_float64_is_np_asarray(value):
    want = _as_asarray(value)
    try:
        got = as_float64(value)
    except Exception as exc:
        got = type(exc)
    if isinstance(want, np.ndarray):
        assert isinstance(got, np.ndarray) and got.dtype == np.float64 and got.shape == want.shape
        assert got.tobytes() == want.tobytes()  # bit for bit, NaN and -0.0 included
    else:
        assert got is want


# -- the files --------------------------------------------------------------------------


def test_files_as_read(tmp_path, topo):
    gt = make_gt(7, seed=3)
    (tmp_path / "gt.json").write_text(json.dumps([g.to_json() for g in gt]))
    sub = _noisy(gt, topo)
    sub["id3"]["rotation_matrix"] = "not numbers"  # stays as parsed, refused when scored
    sub["id5"]["N_landmarks_3d"][7] = [1.0, 2.0]  # ragged: stays as parsed
    (tmp_path / "sub.json").write_text(json.dumps(sub))
    read = load_ground_truth(tmp_path / "gt.json")
    assert [g.id for g in read] == [g.id for g in gt]
    for a, b in zip(read, gt, strict=True):
        assert a.vertices.dtype == np.float64
        assert a.vertices.tobytes() == np.asarray(b.vertices, np.float64).tobytes()
    entries = load_submission(tmp_path / "sub.json")
    assert list(entries) == list(sub)
    assert entries["id0"]["N_landmarks_3d"].dtype == np.float64
    assert (
        entries["id0"]["N_landmarks_3d"].tobytes()
        == np.asarray(sub["id0"]["N_landmarks_3d"]).tobytes()
    )
    assert entries["id3"]["rotation_matrix"] == "not numbers"
    assert isinstance(entries["id5"]["N_landmarks_3d"], list)
    assert gc.isenabled()


def _spoil_gt(entries):
    entries[5]["bbox"] = [1, 2, 0, 4]


def _repeat_gt_id(entries):
    entries[6]["id"] = entries[0]["id"]


def _gt_not_a_list(entries):
    return {"entries": entries}


@pytest.mark.parametrize(
    ("spoil", "message"),
    [
        (_spoil_gt, "[id5] bbox: expected [x, y, w, h] with w, h > 0"),
        (_repeat_gt_id, ": duplicate id(s) id0: each id must appear once"),
        (_gt_not_a_list, ": expected a JSON list of GT entries"),
    ],
)
def test_a_bad_gt_file_is_refused_by_name(tmp_path, spoil, message):
    entries = [g.to_json() for g in make_gt(7, seed=3)]
    value = spoil(entries) or entries
    path = tmp_path / "gt.json"
    path.write_text(json.dumps(value))
    with pytest.raises(SubmissionError) as got:
        load_ground_truth(path)
    assert str(got.value).startswith(str(path)) and message in str(got.value)
    assert gc.isenabled()


def _bad_texts(sub_text: str) -> dict[str, str]:
    body = sub_text[1:-1]
    last = sub_text.rindex('"id6"')
    return {
        # the first id repeated at the end
        "repeated id": "{" + body + ", " + body[: body.index(', "id1"')] + "}",
        # a field the last entry repeats
        "repeated field": sub_text[:last] + '"id6": {"rotation_matrix": 0, ' + sub_text[last + 8 :],
        "truncated": sub_text[: len(sub_text) * 5 // 6],
        "a list": "[" + sub_text + "]",
    }


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("repeated id", ": duplicate id(s) id0: each id must appear once"),
        ("repeated field", " [id6]: repeats the field(s) rotation_matrix: each must appear once"),
        ("truncated", ": invalid or truncated JSON"),
        ("a list", ": expected a JSON object {item_id: prediction}"),
    ],
)
def test_a_bad_submission_is_refused_by_name(tmp_path, topo, case, message):
    text = json.dumps(_noisy(make_gt(7, seed=3), topo))
    path = tmp_path / "sub.json"
    path.write_text(_bad_texts(text)[case])
    with pytest.raises(SubmissionError) as got:
        load_submission(path)
    assert str(got.value).startswith(str(path)) and message in str(got.value)
    assert gc.isenabled()


# -- the scores -------------------------------------------------------------------------


def test_scores_from_files_are_those_of_the_parsed_lists(tmp_path, topo):
    """Bit for bit: every metric of every sample, and every mean, against the scoring of
    the submission as parsed (nested lists of numbers, as before issue 28)."""
    gt = make_gt(9, seed=5)
    sub = _noisy(gt, topo, seed=1)
    sub["id4"]["7_landmarks_3d"] = [[0.1, 0.2, 0.3]] * 7  # malformed: coincident keypoints
    sub["stray"] = sub["id0"]
    del sub["id2"]
    (tmp_path / "gt.json").write_text(json.dumps([g.to_json() for g in gt]))
    (tmp_path / "sub.json").write_text(json.dumps(sub))
    as_parsed = json.loads((tmp_path / "sub.json").read_text())
    for workers in (1, 2):
        want = score(gt, as_parsed, topo, workers=workers, zn_curve=True)
        got = score(
            load_ground_truth(tmp_path / "gt.json"),
            load_submission(tmp_path / "sub.json"),
            topo,
            workers=workers,
            zn_curve=True,
        )
        assert got.to_json() == want.to_json() and got.per_sample == want.per_sample
        assert got.counts["malformed"] == 1 and got.counts["unknown_ids"] == 1
    assert [r["id"] for r in got.per_sample] == [g.id for g in gt if g.id not in ("id2", "id4")]
