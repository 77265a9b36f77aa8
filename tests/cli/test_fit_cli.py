"""``dad3d fit``: pins and landmarks in, predict's files plus the fit out, and its errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from dad3dheads.cli.main import main
from dad3dheads.fitting import HeadFitter
from dad3dheads.headjson import HeadRecord
from dad3dheads.headmodel import assets_from_model, load_head_model

W, H = 320, 240


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A photo-sized image and a known head on it."""
    d = tmp_path_factory.mktemp("fit")
    Image.fromarray(np.full((H, W, 3), 128, np.uint8)).save(d / "img.png")
    data = load_head_model("open")
    fitter = HeadFitter(data, assets_from_model(data))
    truth = fitter.initial(W, H)
    truth.shape[:5] = [1.0, -0.5, 0.3, 0.0, 0.8]
    return d, fitter, truth


def test_fit_from_pins_writes_predict_files_and_residuals(scene, tmp_path, capsys):
    d, fitter, truth = scene
    pix, _ = truth.project(fitter.mesh(truth))
    idx = np.random.default_rng(0).choice(len(pix), 25, replace=False)
    pins = [{"vertex": int(v), "x": float(pix[v, 0]), "y": float(pix[v, 1])} for v in idx]
    (d / "pins.json").write_text(json.dumps({"pins": pins}))
    out = tmp_path / "out"
    assert main(["fit", str(d / "img.png"), "--pins", str(d / "pins.json"), "--out", str(out)]) == 0
    assert "fitted 25 points" in capsys.readouterr().out
    assert {p.name for p in out.iterdir()} == {"img.json", "img_0.obj", "img_overlay.png"}
    (head,) = json.loads((out / "img.json").read_text())["heads"]
    for key in ("landmarks_68", "rotation_matrix", "euler_deg", "model_view_matrix", "params"):
        assert key in head
    fit = head["fit"]
    assert len(fit["pins"]) == 25 and fit["rms_px"] < 1.0
    # predict's schema: the jaw as the joint's axis-angle (the fit opens it about x)
    assert HeadRecord.from_json(head, "img.json").to_json() == head
    jaw = head["params"]["jaw"]
    assert len(jaw) == 3 and jaw[1:] == [0.0, 0.0] and head["schema_version"] == 1
    assert all(p["residual_px"] < 3.0 for p in fit["pins"])
    np.testing.assert_allclose(head["rotation_matrix"], truth.rotation, atol=0.03)


def test_fit_from_landmarks_of_every_format(scene, tmp_path):
    d, fitter, truth = scene
    lm = fitter.landmarks_68(truth)
    as_list = lm.tolist()
    as_list[3] = None  # a missing point
    formats = {
        "list.json": as_list,
        "dict.json": {"landmarks_68": lm.tolist(), "visibility": [1] * 68},
        "predict.json": {"image": "img.png", "heads": [{"landmarks_68": lm.tolist()}]},
    }
    for name, content in formats.items():
        (d / name).write_text(json.dumps(content))
        out = tmp_path / name
        assert (
            main(["fit", str(d / "img.png"), "--landmarks", str(d / name), "--out", str(out)]) == 0
        )
        (head,) = json.loads((out / "img.json").read_text())["heads"]
        assert head["fit"]["rms_px"] < 1.0
        assert len(head["fit"]["landmark_residuals_px"]) == 68


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ([{"vertex": 99999, "x": 1, "y": 2}], "pins.json: pin 0: 'vertex' must be an integer"),
        ("not json", "pins.json: not valid JSON"),
    ],
)
def test_fit_refuses_bad_pins_naming_the_file(scene, tmp_path, capsys, content, message):
    d, _, _ = scene
    f = tmp_path / "pins.json"
    f.write_text(content if isinstance(content, str) else json.dumps(content))
    rc = main(["fit", str(d / "img.png"), "--pins", str(f), "--out", str(tmp_path / "o")])
    assert rc == 1
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_fit_needs_targets(scene, tmp_path, capsys):
    d, _, _ = scene
    assert (
        main(["fit", str(d / "img.png"), "--out", str(tmp_path / "o")]) == 2
    )  # a usage error, as argparse reports them
    assert "give --pins, --landmarks or both" in capsys.readouterr().err
