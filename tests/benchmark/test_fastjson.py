"""Fast reading of the benchmark's JSON files (issue 28): a text parsed in parts on several
cores gives exactly the entries of one parse, a bad file exactly its messages, and the
scores are bit for bit those of the parsed lists."""

import gc
import json
import os
import random
import time

import numpy as np
import orjson
import pytest

from dad3dheads.benchmark import (
    SubmissionError,
    fastjson,
    load_ground_truth,
    load_submission,
    score,
)
from dad3dheads.benchmark.fastjson import gc_paused, parse_in_parts
from dad3dheads.benchmark.filechecks import as_float64
from tests.benchmark.test_benchmark import make_gt, perfect


@pytest.fixture
def in_parts(monkeypatch):
    """Small files read in parts of 2 kB (one per entry) by 3 processes, as the test
    set's are in parts of 32 MB by 2; the list of what each read in parts gave
    (``None``: read whole)."""
    import dad3dheads.benchmark.io as io

    monkeypatch.setattr(fastjson, "PART_BYTES", 2000)
    monkeypatch.setattr(fastjson, "_usable_cores", lambda: 3)
    reads = []

    def spy(*args, **kwargs):
        reads.append(parse_in_parts(*args, **kwargs))
        return reads[-1]

    monkeypatch.setattr(io, "parse_in_parts", spy)
    return reads


def _whole(monkeypatch, load, path):
    """What ``load(path)`` gives (or the message it raises) read in one piece."""
    with monkeypatch.context() as m:
        m.setattr(fastjson, "PART_BYTES", 2**40)
        try:
            return load(path)
        except SubmissionError as exc:
            return str(exc)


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


# -- the parts and their cuts -----------------------------------------------------------


def _parts(text, convert, parts, monkeypatch, cores=3):
    """:func:`parse_in_parts` of ``text`` cut into about ``parts`` parts, on ``cores``."""
    with monkeypatch.context() as m:
        m.setattr(fastjson, "PART_BYTES", max(1, len(text) // parts))
        m.setattr(fastjson, "_usable_cores", lambda: cores)
        return parse_in_parts(bytearray(text), convert)


@pytest.mark.parametrize(("parts", "cores"), [(2, 2), (3, 1), (5, 3), (40, 2)])
def test_parts_of_a_list_and_an_object_are_the_one_parse(parts, cores, monkeypatch):
    rows = [
        {"id": f"{i}", "v": [[i * 0.1, -1e-300, 2.5e17]] * (i % 4), "a": {"k": i}}
        for i in range(40)
    ]
    for value in (rows, {r["id"]: r for r in rows}):
        text = orjson.dumps(value, option=orjson.OPT_INDENT_2 if parts == 3 else 0)
        data = bytearray(text)
        with monkeypatch.context() as m:
            m.setattr(fastjson, "PART_BYTES", len(text) // parts)
            m.setattr(fastjson, "_usable_cores", lambda: cores)
            got = parse_in_parts(data, lambda part: part, extra=len)
        assert got is not None and parts // 2 < len(got[0]) <= parts and got[1] == len(text)
        if isinstance(value, list):
            assert [x for part in got[0] for x in part] == value
        else:
            merged = {k: v for part in got[0] for k, v in part.items()}
            assert merged == value and list(merged) == list(value)
        assert data == text  # the cuts marked in place are undone


def _tricky(rng: random.Random) -> bytes:
    """A JSON list of objects whose strings and nested lists hold the cut's pattern."""
    bits = ['},{"', "}, {", '},"', "\\", '\\"', "]", "[", "{", "}", ",", ":", " "]
    entries = []
    for _ in range(rng.randint(1, 12)):
        text = "".join(rng.choice(bits) for _ in range(rng.randint(0, 8)))
        nested = [{"x": rng.random()} for _ in range(rng.randint(0, 3))]
        entries.append({"s": text, "n": nested, text: [text]})
    return json.dumps(entries, indent=rng.choice([None, 1])).encode()


def test_a_cut_inside_a_string_or_deeper_is_never_taken(monkeypatch):
    """Cuts land in strings and nested lists: each read is refused (``None``) or exact."""
    rng = random.Random(7)
    exact = refused = 0
    for _ in range(300):
        text = _tricky(rng)
        got = _parts(text, lambda part: part, rng.randint(2, 4), monkeypatch, cores=1)
        if got is None:
            refused += 1
        else:
            exact += 1
            assert [x for part in got[0] for x in part] == json.loads(text)
    assert exact > 30 and refused > 30  # both ways are exercised


@pytest.mark.parametrize(
    "text",
    [
        b'[{"a": 1}, {"b": 2}, {"c": 3',
        b'[{"a": 1}, {"b": 2}, {"c": nan}]',
        b'[{"a": 1},{"b": 2}] x',
    ],
)
def test_a_bad_text_is_left_for_the_one_parse(text, monkeypatch):
    assert _parts(text, lambda part: part, 3, monkeypatch) is None


def test_a_refusing_or_dying_part_is_left_for_the_one_parse(monkeypatch):
    text = orjson.dumps([{"i": i} for i in range(30)])

    def refuse(part):
        if part[-1]["i"] == 29:  # the last part, in whichever process takes it
            raise ValueError("no")
        return part

    assert _parts(text, refuse, 3, monkeypatch) is None
    parent = os.getpid()

    def die(part):
        if os.getpid() != parent:
            os._exit(3)  # a child ends without a word
        time.sleep(0.2)  # while this process is busy, the child takes a part
        return part

    assert _parts(text, die, 4, monkeypatch, cores=2) is None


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


def test_files_read_in_parts_are_those_read_whole(tmp_path, topo, in_parts, monkeypatch):
    gt = make_gt(7, seed=3)
    (tmp_path / "gt.json").write_text(json.dumps([g.to_json() for g in gt]))
    sub = _noisy(gt, topo)
    sub["id3"]["rotation_matrix"] = "not numbers"  # stays as parsed, refused when scored
    sub["id5"]["N_landmarks_3d"][7] = [1.0, 2.0]  # ragged: stays as parsed
    (tmp_path / "sub.json").write_text(json.dumps(sub))
    for load, name in ((load_ground_truth, "gt.json"), (load_submission, "sub.json")):
        whole = _whole(monkeypatch, load, tmp_path / name)
        assert not isinstance(whole, str) and _same(load(tmp_path / name), whole)
    assert [r is not None and len(r[0]) for r in in_parts] == [False, 7, False, 7]
    entries = load_submission(tmp_path / "sub.json")
    assert entries["id0"]["N_landmarks_3d"].dtype == np.float64
    assert entries["id3"]["rotation_matrix"] == "not numbers"
    assert isinstance(entries["id5"]["N_landmarks_3d"], list)


def _spoil_gt(entries):
    entries[5]["bbox"] = [1, 2, 0, 4]


def _repeat_gt_id(entries):
    entries[6]["id"] = entries[0]["id"]


def _gt_not_a_list(entries):
    return {"entries": entries}


@pytest.mark.parametrize("spoil", [_spoil_gt, _repeat_gt_id, _gt_not_a_list])
def test_a_bad_gt_file_read_in_parts_gives_the_message_of_one_parse(
    tmp_path, in_parts, monkeypatch, spoil
):
    entries = [g.to_json() for g in make_gt(7, seed=3)]
    value = spoil(entries) or entries
    path = tmp_path / "gt.json"
    path.write_text(json.dumps(value))
    want = _whole(monkeypatch, load_ground_truth, path)
    assert isinstance(want, str)
    with pytest.raises(SubmissionError) as got:
        load_ground_truth(path)
    assert str(got.value) == want


def _bad_texts(sub_text: str) -> dict[str, str]:
    body = sub_text[1:-1]
    last = sub_text.rindex('"id6"')
    return {
        # an id in the first part repeated in the last
        "repeated id": "{" + body + ", " + body[: body.index(', "id1"')] + "}",
        # a field an entry of the last part repeats
        "repeated field": sub_text[:last] + '"id6": {"rotation_matrix": 0, ' + sub_text[last + 8 :],
        "truncated": sub_text[: len(sub_text) * 5 // 6],
        "a list": "[" + sub_text + "]",
    }


@pytest.mark.parametrize("case", ["repeated id", "repeated field", "truncated", "a list"])
def test_a_bad_submission_read_in_parts_gives_the_message_of_one_parse(
    tmp_path, topo, in_parts, monkeypatch, case
):
    text = json.dumps(_noisy(make_gt(7, seed=3), topo))
    path = tmp_path / "sub.json"
    path.write_text(_bad_texts(text)[case])
    want = _whole(monkeypatch, load_submission, path)
    assert isinstance(want, str), want
    with pytest.raises(SubmissionError) as got:
        load_submission(path)
    assert str(got.value) == want


# -- the scores -------------------------------------------------------------------------


def test_scores_from_files_read_in_parts_are_those_of_the_parsed_lists(tmp_path, topo, in_parts):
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
    assert len(in_parts) == 4 and None not in in_parts
    assert [r["id"] for r in got.per_sample] == [g.id for g in gt if g.id not in ("id2", "id4")]


def _same(a, b) -> bool:
    """Equal values, arrays of the same dtype and shape included (ndarray == is elementwise)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and bool((a == b).all())
        )
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    if hasattr(a, "__dataclass_fields__"):
        return type(a) is type(b) and _same(vars(a), vars(b))
    return type(a) is type(b) and a == b
