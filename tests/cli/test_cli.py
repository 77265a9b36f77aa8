import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from dad3dheads import __version__
from dad3dheads.cli.main import main
from tests.headmodel.test_layer import smplx_reference


def read_obj(path):
    v, f = [], []
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            v.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            f.append([int(x) - 1 for x in line.split()[1:4]])
    return np.array(v), np.array(f)


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert __version__ in capsys.readouterr().out
    # the installed console script works too
    out = subprocess.run(
        [sys.executable, "-m", "dad3dheads.cli.main", "--help"], capture_output=True, text=True
    )
    assert out.returncode == 0 and "assets" in out.stdout and "headmodel" in out.stdout


def test_headmodel_export_matches_smplx(tmp_path, flame_pickle):
    path, arrays = flame_pickle
    rng = np.random.default_rng(7)
    params = {
        "shape": rng.normal(size=120).tolist(),
        "expression": rng.normal(size=37).tolist(),
        "global_pose": (rng.normal(size=3) * 0.5).tolist(),
        "neck_pose": (rng.normal(size=3) * 0.2).tolist(),
        "jaw_pose": [0.2, 0.01, -0.02],
        "eye_pose": (rng.normal(size=6) * 0.2).tolist(),
    }
    (tmp_path / "p.json").write_text(json.dumps(params))
    out = tmp_path / "mesh.obj"
    assert (
        main(
            [
                "headmodel",
                "export",
                "--model",
                f"flame:{path}",
                "--out",
                str(out),
                "--params",
                str(tmp_path / "p.json"),
            ]
        )
        == 0
    )
    v, f = read_obj(out)
    assert v.shape == (5023, 3)
    np.testing.assert_array_equal(f, arrays["f"].astype(np.int64))
    t = lambda k, n: torch.tensor([params[k] + [0.0] * (n - len(params[k]))], dtype=torch.float64)  # noqa: E731
    pose = torch.cat(
        [t("global_pose", 3), t("neck_pose", 3), t("jaw_pose", 3), t("eye_pose", 6)], 1
    )
    ref, _ = smplx_reference(arrays, t("shape", 300), t("expression", 100), pose, torch.float64)
    assert np.abs(v - ref[0].numpy()).max() < 1e-5


def test_headmodel_export_defaults_and_ply(tmp_path, flame_pickle, capsys):
    path, _ = flame_pickle
    out = tmp_path / "mean.ply"
    assert main(["headmodel", "export", "--model", f"flame:{path}", "--out", str(out)]) == 0
    assert "element vertex 5023" in out.read_text()
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    "params,message",
    [
        ({"shape": [0.0] * 301}, "'shape' has 301 values, the model has 300"),
        ({"jaw_pose": [0.0, 1.0]}, "'jaw_pose' must have 3 values"),
        ({"smile": [1.0]}, "unknown keys"),
        ({"neck_pose": ["a", 0, 0]}, "finite numbers"),
    ],
)
def test_headmodel_export_bad_params(tmp_path, flame_pickle, capsys, params, message):
    (tmp_path / "p.json").write_text(json.dumps(params))
    out = tmp_path / "m.obj"
    rc = main(
        [
            "headmodel",
            "export",
            "--model",
            f"flame:{flame_pickle[0]}",
            "--out",
            str(out),
            "--params",
            str(tmp_path / "p.json"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 1 and message in err and "p.json" in err
    assert not out.exists()


def test_headmodel_export_missing_model(tmp_path, capsys):
    rc = main(
        [
            "headmodel",
            "export",
            "--model",
            f"flame:{tmp_path}/x.pkl",
            "--out",
            str(tmp_path / "m.obj"),
        ]
    )
    assert rc == 1 and "x.pkl" in capsys.readouterr().err


@pytest.mark.assets
def test_assets_check_reports(tmp_path, assets_dir, flame_pickle, capsys, monkeypatch):
    monkeypatch.delenv("DAD3D_FLAME", raising=False)
    monkeypatch.delenv("DAD3D_ASSETS", raising=False)
    assert main(["assets", "check"]) == 0
    text = capsys.readouterr().out
    assert text.count("[missing]") == 2 and "flame.is.tue.mpg.de" in text
    assert (
        main(
            [
                "assets",
                "check",
                "--assets",
                str(assets_dir),
                "--flame",
                str(flame_pickle[0]),
                "--json",
            ]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["flame"]["shapes"]["shapedirs"] == [5023, 3, 300]
    assert report["assets"]["shapes"]["vertex_set:face"] == [2094]
    assert main(["assets", "check", "--assets", str(tmp_path)]) == 1
    assert "flame_mesh_faces.pt" in capsys.readouterr().out
    monkeypatch.setenv("DAD3D_FLAME", str(tmp_path / "absent.pkl"))
    assert main(["assets", "check"]) == 1
