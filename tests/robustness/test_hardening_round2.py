"""Issue 36's probe, one test per defect fixed (the rest of its items: see the issue)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from dad3dheads.cli.main import main


def test_an_empty_landmark_set_is_one_named_error(tmp_path, capsys):
    """S11: an empty GT list crashed ``benchmark landmarks`` while formatting."""
    gt = tmp_path / "gt.json"
    gt.write_text("[]")
    code = main(["benchmark", "landmarks", "--gt", str(gt), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 1 and "gt.json: no faces" in err and "Traceback" not in err


def test_convert_refuses_a_name_numpy_would_change(tmp_path, capsys):
    """M18: ``convert sub.json x.txt`` said "wrote x.txt" and wrote ``x.txt.npz``."""
    sub = tmp_path / "sub.json"
    sub.write_text(json.dumps({}))
    code = main(["benchmark", "convert", str(sub), str(tmp_path / "x.txt")])
    assert code == 1 and "must end in .npz" in capsys.readouterr().err
    assert not list(tmp_path.glob("x.txt*"))


def test_a_closed_pipe_is_not_an_error(tmp_path):
    """M17: ``dad3d ... --json | head -1`` printed "error: broken pipe" and exited 1."""
    code = (
        "import sys\n"
        "from dad3dheads.cli import main as m\n"
        "def verb(args):\n"
        "    for _ in range(100000):\n"
        "        print('x' * 80)\n"
        "    return 0\n"
        "real = m.build_parser\n"
        "def build():\n"
        "    p = real()\n"
        "    p.set_defaults(func=verb)\n"
        "    return p\n"
        "m.build_parser = build\n"
        "sys.argv = ['dad3d', '--version']\n"
        "sys.exit(m.entry_point())\n"
    )
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.Popen(
        [sys.executable, "-c", code.replace("'--version'", "'assets', 'check'")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read().decode()
    p.wait(timeout=60)
    assert "error" not in err and "Traceback" not in err, err
    assert p.returncode in (0, 141)


def test_a_fixed_onnx_batch_is_bounded(tmp_path, capsys):
    """S12: ``export onnx --batch 100000`` then predict tried 18 GiB."""
    import pytest

    from dad3dheads.defaults import MAX_FIXED_BATCH

    with pytest.raises(SystemExit) as exc:
        main(["export", "onnx", "--out", str(tmp_path / "m.onnx"), "--batch", "100000"])
    assert exc.value.code == 2 and f"1 to {MAX_FIXED_BATCH}" in capsys.readouterr().err
    from dad3dheads.model.onnx_export import export_onnx

    with pytest.raises(ValueError, match="batch must be 1 to"):
        export_onnx(None, tmp_path / "m.onnx", batch=MAX_FIXED_BATCH + 1)  # type: ignore[arg-type]


def test_fit_needs_something_to_fit_to(tmp_path, capsys):
    """M13: empty pins or all-null landmarks "fitted 0 points" with exit 0; neither option
    exited 1, not 2; 67 landmarks were reported as "got list"."""
    import numpy as np
    from PIL import Image

    img = tmp_path / "face.png"
    Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(img)
    out = str(tmp_path / "out")
    assert main(["fit", str(img), "--out", out]) == 2
    assert "give --pins, --landmarks or both" in capsys.readouterr().err
    pins = tmp_path / "pins.json"
    pins.write_text("[]")
    assert main(["fit", str(img), "--pins", str(pins), "--out", out]) == 1
    assert "pins.json: no pin and no visible landmark" in capsys.readouterr().err
    nulls = tmp_path / "nulls.json"
    nulls.write_text(json.dumps([None] * 68))
    assert main(["fit", str(img), "--landmarks", str(nulls), "--out", out]) == 1
    assert "nulls.json: no pin and no visible landmark" in capsys.readouterr().err
    short = tmp_path / "short.json"
    short.write_text(json.dumps([[1.0, 2.0]] * 67))
    assert main(["fit", str(img), "--landmarks", str(short), "--out", out]) == 1
    assert "expected 68 landmarks, got 67 entries" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_fit_refuses_overflowing_and_far_away_numbers(tmp_path, capsys):
    """S8: coordinates of +-1e300, a 400-digit integer or a weight of 1e308 crashed fit
    (OverflowError, "SVD did not converge")."""
    import numpy as np
    from PIL import Image

    img = tmp_path / "face.png"
    Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(img)
    out = str(tmp_path / "out")
    pins = tmp_path / "pins.json"
    cases = [
        ('[{"vertex": 1, "x": 1e300, "y": 5}]', "lies more than 10 image sizes"),
        ('[{"vertex": 1, "x": ' + "9" * 400 + ', "y": 5}]', "'x' must be a finite number"),
        ('[{"vertex": 1, "x": 3, "y": 5, "weight": 1e308}]', "'weight' must be at most"),
        ('[{"vertex": 1, "x": 300000, "y": -300000}]', "lies more than 10 image sizes"),
    ]
    for text, message in cases:
        pins.write_text(text)
        assert main(["fit", str(img), "--pins", str(pins), "--out", out]) == 1
        err = capsys.readouterr().err
        assert "pins.json" in err and message in err and "Traceback" not in err, err
    lm = tmp_path / "lm.json"
    pts = [[30.0, 30.0]] * 68
    lm.write_text(json.dumps([*pts[:67], [1e300, 1e300]]))
    assert main(["fit", str(img), "--landmarks", str(lm), "--out", out]) == 1
    assert "landmark 67 lies more than 10 image sizes" in capsys.readouterr().err
    lm.write_text(json.dumps({"landmarks_68": pts, "visibility": [1e308] * 68}))
    assert main(["fit", str(img), "--landmarks", str(lm), "--out", out]) == 1
    assert "visibility must be 68 numbers from 0 to" in capsys.readouterr().err
    lm.write_text("[[" + "9" * 400 + ", 1]" + ", [1, 1]" * 67 + "]")
    assert main(["fit", str(img), "--landmarks", str(lm), "--out", out]) == 1
    assert "landmark 0 must be [x, y]" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_landmark_sets_refuse_non_images_no_visible_point_and_degenerate_faces(tmp_path):
    """M19: an absolute GT path such as /etc/passwd was read; all 'visible' false gave an
    error without the file; 68 equal points counted as a missed face."""
    import pytest

    from dad3dheads.data.landmarks2d import LandmarkDataError, read_landmark_json

    pts = [[10.0 + i, 20.0 + (i % 7)] for i in range(68)]
    gt = tmp_path / "gt.json"
    cases = [
        ({"image": "/etc/passwd", "landmarks_68": pts}, "not an image file name"),
        ({"image": "a.jpg", "landmarks_68": pts, "visible": [False] * 68}, "marks none"),
        ({"image": "a.jpg", "landmarks_68": [[5.0, 5.0]] * 68}, "span no area"),
    ]
    for entry, message in cases:
        gt.write_text(json.dumps([entry]))
        with pytest.raises(LandmarkDataError, match=message) as exc:
            read_landmark_json(gt)
        assert "gt.json [0]" in str(exc.value)
    gt.write_text(json.dumps([{"image": "a.jpg", "landmarks_68": pts}]))
    assert len(read_landmark_json(gt)) == 1


def test_output_names_stay_unique_under_adversarial_inputs(tmp_path):
    """S2: x/b.jpg was named x__b.jpg, the name of a real input x__b.jpg (beside x__b.png):
    one result was lost. Names are unique by construction, also ignoring case."""
    import random

    from dad3dheads.inference.batch import output_names

    t = tmp_path
    files = [t / "x" / "b.jpg", t / "y" / "b.jpg", t / "x__b.jpg", t / "x__b.png"]
    names = output_names(files)
    assert len({n.lower() for n in names}) == 4, names
    assert output_names([t / "A.jpg", t / "a.png"]) == ["A.jpg", "a.png"]
    rng = random.Random(36)
    parts = ["a", "A", "b", "x__b", "a-2", "x", "y"]
    for _ in range(300):
        fs = []
        for _ in range(rng.randint(2, 7)):
            folder = rng.choice(["", "x", "y", "x/y"])
            fs.append(t / folder / f"{rng.choice(parts)}.{rng.choice(['jpg', 'png', 'JPG'])}")
        fs = list(dict.fromkeys(fs))
        names = output_names(fs)
        assert len({n.lower() for n in names}) == len(fs), (fs, names)


def test_a_box_off_the_image_is_refused_and_overlays_stay_bounded(tmp_path, capsys):
    """S3: --bbox -500000,-500000,1000000,1000000 allocated without bound (the overlay's dot
    size followed the box), after the JSON and OBJ were written."""
    import numpy as np
    from PIL import Image

    from dad3dheads.inference.outputs import draw_head

    img = tmp_path / "face.png"
    Image.fromarray(np.full((64, 80, 3), 128, np.uint8)).save(img)
    out = tmp_path / "out"
    args = ["predict", str(img), "--out", str(out), "--no-progress"]
    assert main([*args, "--bbox", "-500000,-500000,1000000,1000000"]) == 1
    assert "does not lie on the 80x64 image" in capsys.readouterr().err
    assert not list(out.glob("face*"))  # nothing of the refused image was written
    # drawing a head whose box is a million pixels: bounded by the picture
    canvas = np.zeros((64, 80, 3), np.uint8)
    huge = (-5e5, -5e5, 1e6, 1e6)
    pts = np.random.default_rng(0).uniform(-5e5, 5e5, (68, 2))
    draw_head(canvas, pts, np.zeros((0, 3), int), huge, pts, np.eye(3), huge)
    assert canvas.shape == (64, 80, 3)


def test_a_failed_overlay_leaves_nothing_of_that_image(tmp_path, monkeypatch):
    """S3 / M14: the JSON and OBJ were written before the overlay; now all or nothing."""
    import numpy as np
    import pytest

    import dad3dheads.inference.outputs as outputs
    from dad3dheads.inference.predictor import ImagePrediction

    def boom(*a, **k):
        raise MemoryError("no room for the overlay")

    monkeypatch.setattr(outputs, "overlay_image", boom)
    res = ImagePrediction(image="x.png", size=(8, 8), heads=[])
    with pytest.raises(MemoryError):
        outputs.write_prediction(
            res, np.zeros((8, 8, 3), np.uint8), tmp_path, "x", np.zeros((0, 3))
        )
    assert list(tmp_path.iterdir()) == []


def test_file_names_that_are_not_utf8(tmp_path, capsys):
    """S5: predict, fit and annotate init crashed on a name with non-UTF-8 bytes ("surrogates
    not allowed"); init left copied images without rows."""
    import os

    import numpy as np
    from PIL import Image

    folder = tmp_path / "in"
    folder.mkdir()
    name = os.fsdecode(b"face\xff.png")
    Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(folder / name)
    pins = tmp_path / os.fsdecode(b"pins\xfe.json")
    pins.write_text(json.dumps([{"vertex": 1, "x": 30, "y": 30}] * 8))
    assert main(["predict", str(folder), "--out", str(tmp_path / "p"), "--no-progress"]) == 0
    written = json.loads(next((tmp_path / "p").glob("*.json")).read_text())
    assert written["image"].endswith("face\\xff.png")
    assert main(["fit", str(folder / name), "--pins", str(pins), "--out", str(tmp_path / "f")]) == 0
    assert main(["annotate", "init", str(tmp_path / "proj"), "--images", str(folder)]) == 0
    from dad3dheads.annotate.project import Project

    rows = Project.open(tmp_path / "proj").store.images()
    assert [r.original_name for r in rows] == ["face\\xff.png"]
    assert "Traceback" not in capsys.readouterr().err


def test_write_failures_name_the_users_path_not_a_temporary_one(tmp_path, monkeypatch):
    """M12: errors named .newproj.xxxx, /proc/.m.onnx.NNNN.tmp and m.obj.tmp."""
    import numpy as np
    import pytest

    from dad3dheads.annotate import project as project_mod
    from dad3dheads.errors import InputError
    from dad3dheads.headmodel.export import save_obj

    blocked = tmp_path / "file"
    blocked.write_text("x")
    with pytest.raises(InputError) as exc:
        save_obj(blocked / "m.obj", np.zeros((3, 3)), np.array([[0, 1, 2]]))
    assert str(exc.value).startswith(f"{blocked / 'm.obj'}: cannot write") and ".tmp" not in str(
        exc.value
    )
    with pytest.raises(InputError) as exc:
        project_mod._new_project(blocked / "proj", "open", 10)
    assert str(exc.value).startswith(f"{blocked / 'proj'}: cannot make") and ".proj." not in str(
        exc.value
    )
