"""A checkpoint file must not run code when it is opened (issue 24): every entry point
that reads one refuses a pickle naming a callable, with the file in the message."""

import pickle

import pytest
import torch

from dad3dheads.cli.main import main
from dad3dheads.model.checkpoint import export_model
from dad3dheads.model.checkpoint import load_model as load_checkpoint


class _Touch:
    """Unpickling this calls ``open(path, "w")``: the file appears if the load runs code."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


@pytest.fixture
def evil(tmp_path):
    marker = tmp_path / "PWNED"
    torch_file = tmp_path / "evil.ckpt"
    torch.save({"dad3d": _Touch(marker), "state_dict": {}}, torch_file)
    plain = tmp_path / "plain.ckpt"
    plain.write_bytes(pickle.dumps({"dad3d": _Touch(marker)}))
    return marker, [torch_file, plain]


def test_load_and_export_refuse_code(evil, tmp_path):
    marker, files = evil
    for f in files:
        with pytest.raises(ValueError, match=f"{f.name}.*no file runs code"):
            load_checkpoint(f)
        with pytest.raises(ValueError, match=f.name):
            export_model(f, tmp_path / "out.pt", "x")
    assert not marker.exists()


def test_init_from_refuses_code(evil):
    """``model.init_from`` reads its file through the same loader, before any network
    is compared."""
    from dad3dheads.train.fit import init_weights

    marker, files = evil
    for f in files:
        with pytest.raises(ValueError, match=f.name):
            init_weights(None, f)  # type: ignore[arg-type]
    assert not marker.exists()


def test_cli_entry_points_refuse_code(evil, tmp_path, capsys):
    from PIL import Image
    from skimage import data as skdata

    marker, files = evil
    photo = tmp_path / "a.png"
    Image.fromarray(skdata.astronaut()).save(photo)
    for f in files:
        rc = main(
            [
                "predict",
                str(photo),
                "--out",
                str(tmp_path / "o"),
                "--checkpoint",
                str(f),
                "--bbox",
                "177,56,95,120",
                "--no-progress",
            ]
        )
        assert rc == 1 and f.name in capsys.readouterr().err
    assert not marker.exists()


def test_predict_dataset_refuses_code(evil, tmp_path, capsys):
    from dad3dheads.synth import SynthConfig, synthesize

    marker, files = evil
    root = tmp_path / "d"
    synthesize(root, {"test": 1}, SynthConfig(seed=3, antialias=1), progress=False)
    for f in files:
        rc = main(
            [
                "predict-dataset",
                "--checkpoint",
                str(f),
                "--dataset",
                str(root),
                "--split",
                "test",
                "--out",
                str(tmp_path / "sub.json"),
            ]
        )
        assert rc == 1 and f.name in capsys.readouterr().err
    assert not marker.exists() and not (tmp_path / "sub.json").exists()


def test_shipped_models_load_as_tensors_only():
    from dad3dheads.inference import MODELS, model_checkpoint

    for name in MODELS:
        torch.load(model_checkpoint(name), map_location="cpu", weights_only=True)
