"""One head of predict's / fit's JSON: written as before (plus its schema version), read
back to the same JSON, and a bad head refused by name."""

from __future__ import annotations

import copy
import json

import numpy as np
import orjson
import pytest

from dad3dheads.errors import InputError
from dad3dheads.geometry.crop import CropTransform
from dad3dheads.headjson import SCHEMA_VERSION, HeadRecord
from dad3dheads.inference.predictor import HeadPrediction


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _prediction(rng: np.random.Generator, with_445: bool = False) -> HeadPrediction:
    return HeadPrediction(
        bbox=(177.0, 56.0, 95.0, 120.0),
        score=0.99948321,
        head_box=(162.754, 35.8432, 123.5011, 142.8),
        landmarks_68=rng.uniform(0, 300, (68, 2)),
        landmarks_68_3d=rng.uniform(0, 300, (68, 2)),
        landmarks_191=rng.uniform(0, 300, (191, 2)),
        landmarks_445=rng.uniform(0, 300, (445, 2)) if with_445 else None,
        vertices=rng.normal(size=(10, 3)),
        mesh_vertices=rng.normal(size=(10, 3)),
        rotation_matrix=_rotation(rng),
        rotation_view=_rotation(rng),
        focal_length=551.1437,
        euler_deg={"yaw": 3.24712, "pitch": -4.3361, "roll": 0.00049},
        translation=[0.0094251, 0.0764953, 0.1704594],
        scale=6.14201549,
        crop=CropTransform(origin=(150.0, 21.0), scale=0.7441860465116279, pad=(8.0, 0.0)),
        params={
            "shape": rng.normal(size=7).tolist(),
            "expression": rng.normal(size=5).tolist(),
            "jaw": rng.normal(size=3).tolist(),
            "rotation_6d": rng.normal(size=6).tolist(),
        },
        face_frame=_rotation(rng),
    )


def _written_before_the_schema_version(h: HeadPrediction) -> dict:
    """HeadPrediction.to_json as it was before issue 39 (the reference it must equal)."""

    def pts(a):
        return None if a is None else np.round(a, 3).tolist()

    out = {
        "bbox": [round(float(v), 2) for v in h.bbox],
        "score": round(float(h.score), 5),
        "head_box": [round(float(v), 2) for v in h.head_box],
        "landmarks_68": pts(h.landmarks_68),
        "landmarks_68_3d": pts(h.landmarks_68_3d),
        "landmarks_191": pts(h.landmarks_191),
    }
    if h.landmarks_445 is not None:
        out["landmarks_445"] = pts(h.landmarks_445)
    out.update(
        rotation_matrix=np.round(h.rotation_matrix, 7).tolist(),
        rotation_matrix_view=np.round(h.rotation_view, 7).tolist(),
        rotation_matrix_face=np.round(h.pose_rotation(), 7).tolist(),
        euler_deg={k: round(v, 3) for k, v in h.euler_deg.items()},
        euler_convention="dad3d",
        focal_length=None if h.focal_length is None else round(h.focal_length, 2),
        translation=[round(v, 6) for v in h.translation],
        scale=round(h.scale, 6),
        crop={"origin": list(h.crop.origin), "scale": h.crop.scale, "pad": list(h.crop.pad)},
        params={k: [round(x, 6) for x in v] for k, v in h.params.items()},
    )
    return out


@pytest.mark.parametrize("with_445", [False, True])
def test_predict_writes_what_it_wrote_plus_the_schema_version_first(with_445):
    h = _prediction(np.random.default_rng(1), with_445)
    got = h.to_json()
    assert next(iter(got)) == "schema_version" and got.pop("schema_version") == SCHEMA_VERSION
    want = _written_before_the_schema_version(h)
    assert list(got) == list(want)  # the keys in the same order: the same bytes
    assert orjson.dumps(got, option=orjson.OPT_INDENT_2) == orjson.dumps(
        want, option=orjson.OPT_INDENT_2
    )


def _fit_record(rng: np.random.Generator) -> HeadRecord:
    return HeadRecord(
        bbox=(10.0, 20.5, 30.25, 40.0),
        score=None,
        head_box=(5.0, 6.0, 70.0, 80.0),
        landmarks_68=rng.uniform(0, 300, (68, 2)),
        landmarks_191=None,
        rotation_matrix=_rotation(rng),
        rotation_matrix_view=_rotation(rng),
        euler_deg={"yaw": 1.0, "pitch": 2.0, "roll": 3.0},
        focal_length=800.0,
        params={"shape": [0.1, 0.2], "expression": [], "jaw": [0.05, 0.0, 0.0]},
        model_view_matrix=rng.normal(size=(4, 4)),
        projection_matrix=rng.normal(size=(4, 4)),
        fit={"rms_px": 0.5, "pins": [], "stage": "full"},
    )


@pytest.mark.parametrize("kind", ["predict", "predict_445", "fit"])
def test_to_json_from_json_to_json_is_the_same_json(kind):
    rng = np.random.default_rng(2)
    if kind == "fit":
        first = _fit_record(rng).to_json()
    else:
        first = _prediction(rng, kind == "predict_445").to_json()
    text = orjson.dumps(first, option=orjson.OPT_INDENT_2)  # through the file's bytes
    again = HeadRecord.from_json(json.loads(text), "a.json: head 0").to_json()
    assert again == first
    assert orjson.dumps(again, option=orjson.OPT_INDENT_2) == text


def _head() -> dict:
    return _prediction(np.random.default_rng(3)).to_json()


def test_a_missing_schema_version_is_named():
    head = _head()
    del head["schema_version"]
    with pytest.raises(InputError, match=r"^a.json: head 0: no schema_version \(expected 1"):
        HeadRecord.from_json(head, "a.json: head 0")


@pytest.mark.parametrize("version", [2, 0, "1", True, None])
def test_another_schema_version_is_refused(version):
    head = _head()
    head["schema_version"] = version
    with pytest.raises(InputError, match=rf"^x: schema_version {version!r}, expected 1"):
        HeadRecord.from_json(head, "x")


def _set(path: str, value):
    def change(head: dict) -> None:
        *parents, last = path.split(".")
        d = head
        for p in parents:
            d = d[p]
        if value is KeyError:
            del d[last]
        else:
            d[last] = value

    return change


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (_set("landmarks_68", [[1.0, 2.0]] * 67), "landmarks_68: expected 68 [x, y] points"),
        (_set("landmarks_68", KeyError), "no 'landmarks_68'"),
        (_set("landmarks_191", "none"), "landmarks_191: expected 191 [x, y] points or null"),
        (_set("rotation_matrix", [[1, 0, 0], [0, 1, 0], [0, 0, None]]), "rotation_matrix: "),
        (_set("rotation_matrix_face", [[1, 0], [0, 1]]), "rotation_matrix_face: expected a 3"),
        (_set("bbox", [1, 2, -3, 4]), "bbox: expected [x, y, w, h] with w, h >= 0"),
        (_set("bbox", [1, 2, 3, True]), "bbox: expected 4 finite numbers"),
        (_set("score", "high"), "score: expected a finite number or null, got 'high'"),
        (_set("focal_length", -5), "focal_length: expected a positive number or null"),
        (_set("euler_deg.roll", KeyError), "euler_deg: expected an object of yaw, pitch and roll"),
        (_set("euler_convention", "xyz"), "euler_convention: expected 'dad3d', got 'xyz'"),
        (_set("translation", [0.1, 0.2]), "translation: expected 3 finite numbers"),
        (_set("crop.scale", 0), "crop: expected an object of origin [x, y], scale > 0"),
        (_set("params.jaw", 0.1), "params.jaw: expected a list of finite numbers, got 0.1"),
        (_set("fit", [1]), "fit: expected an object, got a list of 1"),
        (_set("landmark_68", []), "unknown keys ['landmark_68']"),
    ],
)
def test_a_bad_field_is_named(change, message):
    head = copy.deepcopy(_head())
    change(head)
    with pytest.raises(InputError) as exc:
        HeadRecord.from_json(head, "p.json: head 0")
    assert str(exc.value).startswith("p.json: head 0: ") and message in str(exc.value)


def test_not_an_object_is_named():
    with pytest.raises(InputError, match=r"^h: expected a head as a JSON object, got a list of 2"):
        HeadRecord.from_json([1, 2], "h")
