"""Split files name images and annotations inside the dataset folder (issue 24):
``../`` or an absolute path is an error naming the split file, so ``dataset check``
and every reader never open a file outside the dataset."""

import json

import pytest

from dad3dheads.cli.main import main
from dad3dheads.data.format import DatasetFormatError, read_split
from dad3dheads.synth import SynthConfig, synthesize


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("paths") / "d"
    synthesize(root, {"val": 2}, SynthConfig(seed=5, antialias=1), progress=False)
    return root / "DAD-3DHeadsDataset"


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("img_path", "../../../../etc/passwd"),
        ("img_path", "images/../../outside.png"),
        ("img_path", "/etc/passwd"),
        ("img_path", "C:\\\\Windows\\\\win.ini"),
        ("annotation_path", "../../../../etc/passwd"),
    ],
)
def test_paths_leaving_the_dataset_are_errors(dataset, tmp_path, capsys, key, value):
    split = dataset / "val" / "val.json"
    original = split.read_text()
    try:
        records = json.loads(original)
        records[1][key] = value
        split.write_text(json.dumps(records))
        with pytest.raises(DatasetFormatError, match=r"val\.json.*inside the dataset folder"):
            read_split(dataset, "val")
        assert main(["dataset", "check", str(dataset), "--split", "val"]) == 1
        out = capsys.readouterr().out
        assert "val.json" in out and "inside the dataset folder" in out
        assert "not found" not in out  # nothing outside was looked up
    finally:
        split.write_text(original)
    assert len(read_split(dataset, "val")) == 2  # the restored file reads again


def test_links_inside_the_dataset_still_work(dataset, tmp_path):
    """The check is on the path as written: a linked set (tools/merge_datasets.py) reads."""
    linked = tmp_path / "linked" / "DAD-3DHeadsDataset" / "val"
    linked.parent.mkdir(parents=True)
    linked.symlink_to(dataset / "val")
    assert len(read_split(linked.parent, "val")) == 2
