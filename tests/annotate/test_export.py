"""``export_project``: fits to the DAD-3DHeads layout, which ``dad3d dataset check`` passes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dad3dheads.annotate.export import export_project
from dad3dheads.annotate.project import Project
from dad3dheads.annotate.service import AnnotationService
from dad3dheads.cli.main import main
from dad3dheads.errors import InputError

from .conftest import H, W, known_head, pins_of


@pytest.fixture
def fitted(project, head):
    """Image 1 fitted and done (with attributes), image 2 fitted, image 3 untouched."""
    s = AnnotationService(Project.open(project))
    truth = known_head(head)
    a = s.put_pins(1, "main", pins_of(head, truth, 20), 0, "ann")
    s.put_attributes(1, "main", {"gender": "male", "occlusions": False}, a["version"], "ann")
    assert s.put_status(1, "main", "done", 2, "ann")["status"] == "done"
    s.put_pins(2, "main", pins_of(head, known_head(head, yaw_deg=-30), 12, seed=3), 0, "ann")
    return project, truth


def test_export_passes_dataset_check(fitted, tmp_path, head, capsys):
    project, truth = fitted
    report = export_project(project, tmp_path / "ds", "train", only_done=False)
    assert len(report.written) == 2 and report.skipped == {
        Project.open(project).store.image(3).file: "not fitted"
    }
    assert main(["dataset", "check", str(tmp_path / "ds"), "--head-model", "open"]) == 0
    assert "0 problem(s)" in capsys.readouterr().out
    records = json.loads(report.split_file.read_text())
    rec = records[0]
    assert rec["attributes"] == {"gender": "male", "occlusions": False}
    assert rec["item_id"] == Path(Project.open(project).store.image(1).file).stem
    ann = json.loads((report.split_file.parent.parent / rec["annotation_path"]).read_text())
    v = np.asarray(ann["vertices"])
    assert v.shape == (head.num_vertices, 3)
    # the stored matrices put the mesh where the fit put it, the bbox around the head
    MV, P = np.asarray(ann["model_view_matrix"]), np.asarray(ann["projection_matrix"])
    c = np.c_[v, np.ones(len(v))] @ (P @ MV).T
    px = np.stack([c[:, 0] / c[:, 3], H - c[:, 1] / c[:, 3]], 1)
    true_px, _ = truth.project(head.fitter.mesh(truth))
    face = head.assets.vertex_sets["face"]
    assert np.abs(px[face] - true_px[face]).max() < 2.0
    x, y, w, h = rec["bbox"]
    assert min(x, y) >= 0 and x + w <= W and y + h <= H and min(w, h) > 20


def test_only_done_overwrite_and_nothing_to_export(fitted, tmp_path, capsys):
    project, _ = fitted
    root = tmp_path / "ds"
    assert len(export_project(project, root, "val", only_done=True).written) == 1
    with pytest.raises(InputError, match="already exists"):
        export_project(project, root, "val")
    assert len(export_project(project, root, "val", overwrite=True, only_done=False).written) == 2
    with pytest.raises(InputError, match="nothing to export from track 'bob'"):
        export_project(project, tmp_path / "other", "train", track="bob", only_done=False)
    assert not (tmp_path / "other").exists()
    argv = ["annotate", "export", str(project), "--out", str(root), "--split", "test"]
    code = main([*argv, "--only-done", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and len(out["written"]) == 1 and len(out["skipped"]) == 2
    assert main(["dataset", "check", str(root), "--head-model", "open"]) == 0


def test_a_failed_export_leaves_no_empty_dataset_and_names_the_users_path(
    fitted, tmp_path, monkeypatch
):
    """Issue 36, M12: a failed export left an empty DAD-3DHeadsDataset/ and named internal
    temp paths (.dad3d-partial/new)."""
    import dad3dheads.annotate.export as export

    project, _ = fitted

    def full(*a, **k):
        raise OSError(28, "No space left on device", str(tmp_path / "x/.dad3d-partial/new/a.png"))

    monkeypatch.setattr(export, "write_sample", full)
    root = tmp_path / "x"
    with pytest.raises(InputError) as exc:
        export_project(project, root, "train")
    assert str(exc.value).startswith(f"{root}: cannot write the export (No space left")
    assert ".dad3d-partial" not in str(exc.value)
    assert not root.exists()


def test_export_takes_done_images_unless_told_all(fitted, tmp_path, capsys):
    """Issue 38, 13: export took images still in progress unless --only-done was given."""
    project, _ = fitted
    files = {row.id: row.file for row in Project.open(project).store.images()}
    report = export_project(project, tmp_path / "lib", "train")
    assert report.written == [Path(files[1]).stem]  # image 2 is fitted, in progress
    assert report.skipped[files[2]] == "status 'in_progress', not 'done'"
    argv = ["annotate", "export", str(project), "--out", str(tmp_path / "ds"), "--json"]
    assert main([*argv, "--split", "train"]) == 0
    assert json.loads(capsys.readouterr().out)["written"] == [Path(files[1]).stem]
    assert main([*argv, "--split", "val", "--all"]) == 0
    assert len(json.loads(capsys.readouterr().out)["written"]) == 2
    with pytest.raises(SystemExit):
        main([*argv, "--split", "test", "--all", "--only-done"])
    assert "not allowed with argument" in capsys.readouterr().err
