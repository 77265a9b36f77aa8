"""``dad3d dataset check`` on annotations whose matrices cannot be used and on split
files that are not there (issue 24): each is a problem naming its file, or, for a
split that is simply absent from a dataset, a line saying which."""

import json

import numpy as np
import pytest

from dad3dheads.cli.main import main
from dad3dheads.data.check import check_dataset
from dad3dheads.headmodel import load_head_model
from tests.data.test_format_check import make_dataset


@pytest.fixture(scope="module")
def open_model():
    return load_head_model("open")


def _rotation(axis, angle):
    import torch

    from dad3dheads.geometry import axis_angle_to_matrix

    return axis_angle_to_matrix(torch.tensor(np.asarray(axis) * angle)).numpy()


def _set(d, key, value):
    path = d / "train" / "annotations" / "s0.json"
    raw = json.loads(path.read_text())
    raw[key] = np.asarray(value, dtype=float).tolist()
    path.write_text(json.dumps(raw))
    return path


def _mv(linear, t=(0.0, 0.0, -0.9), bottom=(0.0, 0.0, 0.0, 1.0)):
    mv = np.eye(4)
    mv[:3, :3], mv[:3, 3], mv[3] = linear, t, bottom
    return mv


SHEAR = np.array([[1.0, 0.3, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("model_view_matrix", np.zeros((4, 4)), "'model_view_matrix' is singular"),
        ("model_view_matrix", _mv(np.zeros((3, 3))), "'model_view_matrix' is singular"),
        ("model_view_matrix", _mv(np.diag([1.0, 1.0, 0.0])), "'model_view_matrix' is singular"),
        ("model_view_matrix", _mv(np.diag([1.0, 1.0, 2.0])), "not a rotation times a scale"),
        ("model_view_matrix", _mv(SHEAR), "not a rotation times a scale"),
        ("model_view_matrix", _mv(np.diag([1.0, 1.0, -1.0])), "a reflection"),
        ("model_view_matrix", _mv(np.eye(3), bottom=(0, 0, 1, 1)), "bottom row"),
        ("projection_matrix", np.zeros((4, 4)), "'projection_matrix' is not invertible"),
        ("projection_matrix", np.ones((4, 4)), "'projection_matrix' is not invertible"),
    ],
)
def test_unusable_matrices_are_problems(tmp_path, open_model, capsys, key, value, message):
    d = make_dataset(tmp_path, open_model, n=2)
    path = _set(d, key, value)
    problems, _ = check_dataset(tmp_path, ["train"])
    assert [p.path for p in problems] == [str(path)]
    assert message in problems[0].message
    assert main(["dataset", "check", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert f"{path}: " in out and message in out


@pytest.mark.parametrize(
    "linear", [2.5 * _rotation([0, 1, 0], 0.7), 0.01 * _rotation([1, 0, 0], -1.2), np.eye(3)]
)
def test_rotation_times_a_scale_is_fine(tmp_path, open_model, linear):
    d = make_dataset(tmp_path, open_model, n=1)
    _set(d, "model_view_matrix", _mv(linear))
    assert check_dataset(tmp_path, ["train"]) == ([], {"train": 1})


def test_an_explicit_split_without_its_file_is_a_problem(tmp_path, open_model, capsys):
    d = make_dataset(tmp_path, open_model, n=1)
    problems, counts = check_dataset(tmp_path, ["train", "val"])
    missing = d / "val" / "val.json"
    assert [str(p) for p in problems] == [f"{missing}: split file not found"]
    assert counts == {"train": 1}
    assert main(["dataset", "check", str(tmp_path), "--split", "val"]) == 1
    assert f"{missing}: split file not found" in capsys.readouterr().out


def test_absent_default_splits_are_named(tmp_path, open_model, capsys):
    from dad3dheads.data.check import check_dataset_report

    d = make_dataset(tmp_path, open_model, n=1)
    report = check_dataset_report(tmp_path)
    assert report.problems == [] and report.samples == {"train": 1}
    assert report.absent == {s: str(d / s / f"{s}.json") for s in ("val", "test")}
    assert main(["dataset", "check", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "not found (not checked): val" in out and str(d / "val" / "val.json") in out
    assert str(d / "test" / "test.json") in out
    assert main(["dataset", "check", str(tmp_path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["absent_splits"] == report.absent and rep["problems"] == []
    assert rep["samples"] == {"train": 1}


def test_no_split_file_at_all_is_a_problem(tmp_path, open_model, capsys):
    d = make_dataset(tmp_path, open_model, n=1)
    (d / "train" / "train.json").unlink()
    assert main(["dataset", "check", str(tmp_path), "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert len(rep["problems"]) == 1 and "no split file" in rep["problems"][0]["message"]
    assert set(rep["absent_splits"]) == {"train", "val", "test"}
