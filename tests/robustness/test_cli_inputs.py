"""The command line refuses bad values before any work, parses arguments as users type
them, never writes one input's result over another's, and tells a bug from bad input
(issue 24)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from dad3dheads.cli import main as cli_main
from dad3dheads.cli.main import main


def _photo(path, seed):
    import skimage.data

    a = np.asarray(skimage.data.astronaut())[:256, 96:352].copy()
    a[:8, :8] = seed * 40  # a different picture for each seed
    Image.fromarray(a).save(path)
    return path


@pytest.mark.parametrize(
    "argv, message",
    [
        (["predict", "x.jpg", "--out", "o", "--focal", "inf"], "--focal: must lie in"),
        (["predict", "x.jpg", "--out", "o", "--focal", "1e-9"], "--focal: must lie in"),
        (["predict", "x.jpg", "--out", "o", "--focal", "nan"], "--focal: must lie in"),
        (["predict", "x.jpg", "--out", "o", "--score-threshold", "2"], "--score-threshold"),
        (["predict", "x.jpg", "--out", "o", "--score-threshold", "0"], "--score-threshold"),
        (["predict", "x.jpg", "--out", "o", "--batch-size", "0"], "--batch-size: must be at"),
        (["predict", "x.jpg", "--out", "o", "--shift", "-1"], "--shift: must lie in"),
        (["predict", "x.jpg", "--out", "o", "--bbox", "1,2,3"], "--bbox: expected X,Y,W,H"),
        (["predict", "x.jpg", "--out", "o", "--bbox", "1,2,0,3"], "--bbox: width and height"),
        (["predict-dataset", "--dataset", "d", "--out", "s.json", "--batch-size", "0"], "at least"),
        (["dataset", "import-landmarks", "--gt", "g", "--out", "o", "--score-threshold", "2"], ""),
        (["dataset", "sheet", "r", "--out", "s.png", "--count", "0"], "--count"),
        (["benchmark", "landmarks", "--gt", "g", "--out", "o", "--stability", "-1"], ""),
        (["demo", "--out", "o", "--workers", "0"], "--workers"),
    ],
)
def test_out_of_range_values_are_refused_by_the_parser(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "error: argument" in err and message in err


def test_negative_bbox_without_equals_sign():
    args = cli_main.parse_args(
        cli_main.build_parser(), ["predict", "x.jpg", "--out", "o", "--bbox", "-500,-500,100,100"]
    )
    assert args.bbox == [(-500.0, -500.0, 100.0, 100.0)]
    args = cli_main.parse_args(
        cli_main.build_parser(), ["predict", "x.jpg", "--bbox", "-5.5,-2e1,100,100", "--out", "o"]
    )
    assert args.bbox == [(-5.5, -20.0, 100.0, 100.0)]


def test_overrides_after_flags():
    args = cli_main.parse_args(
        cli_main.build_parser(),
        ["train", "a.x=1", "--no-progress", "b.y=2", "--config", "c.yaml", "c.z=3"],
    )
    assert args.overrides == ["a.x=1", "b.y=2", "c.z=3"] and args.no_progress
    with pytest.raises(SystemExit):
        cli_main.parse_args(cli_main.build_parser(), ["train", "a.x=1", "--nope"])
    with pytest.raises(SystemExit):  # verbs without overrides take none
        cli_main.parse_args(cli_main.build_parser(), ["predict", "x.jpg", "--out", "o", "a.b=1"])


def test_output_names_are_unique_and_each_holds_its_own_input(tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    for k, name in enumerate(["a.jpg", "a.png", "a-1.png"]):
        _photo(src / name, k)
    out = tmp_path / "out"
    code = main(
        [
            "predict",
            str(src),
            "--out",
            str(out),
            "--bbox",
            "60,40,130,160",
            "--no-flip",
            "--no-progress",
            "--json",
        ]
    )
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    by_input = {r["input"]: r["files"] for r in report["written"]}
    assert len(by_input) == 3
    jsons = [next(f for f in files if f.endswith(".json")) for files in by_input.values()]
    assert len(set(jsons)) == 3  # three different result files
    for inp, files in by_input.items():
        result = json.loads(Path(next(f for f in files if f.endswith(".json"))).read_text())
        assert result["image"] == inp  # each file holds its own input's result
    assert (out / "a-1.json").exists() and (out / "a.jpg.json").exists()
    assert (out / "a.png.json").exists() and (out / "a.png_overlay.png").exists()


def test_same_name_in_two_folders(tmp_path):
    from dad3dheads.inference.batch import output_names

    files = [tmp_path / "x" / "a.jpg", tmp_path / "y" / "a.jpg", tmp_path / "y" / "b.jpg"]
    assert output_names(files) == ["x__a.jpg", "y__a.jpg", "b"]


def test_out_that_is_a_file_fails_before_any_work(tmp_path, monkeypatch, capsys):
    import dad3dheads.inference as inference

    def no_model(*a, **k):  # reaching the model means the check came too late
        raise AssertionError("model loaded before --out was checked")

    monkeypatch.setattr(inference.Predictor, "load", no_model)
    photo = _photo(tmp_path / "p.jpg", 0)
    taken = tmp_path / "taken"
    taken.write_text("keep me")
    assert main(["predict", str(photo), "--out", str(taken), "--bbox", "1,1,50,50"]) == 1
    assert "exists and is not a folder" in capsys.readouterr().err
    assert taken.read_text() == "keep me"

    import dad3dheads.model.checkpoint as checkpoint

    monkeypatch.setattr(checkpoint, "load_model", no_model)
    folder = tmp_path / "dir.json"
    folder.mkdir()
    for out, why in [(folder, "is a folder"), (tmp_path / "sub.txt", "expected a .json or .npz")]:
        argv = ["predict-dataset", "--dataset", str(tmp_path), "--out", str(out)]
        assert main(argv) == 1
        assert why in capsys.readouterr().err


def test_a_bug_is_a_traceback_with_please_report(monkeypatch, capsys):
    import dad3dheads.cli.dataset_cmd as dataset_cmd

    def buggy(args):
        return {}["missing"]  # a KeyError: a bug, not the user's input

    monkeypatch.setattr(dataset_cmd, "run_stats", buggy)
    code = main(["dataset", "stats", "r", "--out", "o"])
    err = capsys.readouterr().err
    assert code == 70
    assert "Traceback" in err and "KeyError" in err and "please report" in err


def test_a_project_error_is_one_line(tmp_path, capsys):
    code = main(["predict", str(tmp_path / "nothing.jpg"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    assert (
        err.strip() == f"dad3d predict: error: {tmp_path / 'nothing.jpg'}: no such file or folder"
    )


def test_no_broken_pipe_error_with_head():
    cmd = f"{sys.executable} -c 'from dad3dheads.cli.main import entry_point; entry_point()' "
    out = subprocess.run(
        cmd + "benchmark --help | head -c 10", shell=True, capture_output=True, text=True
    )
    assert "BrokenPipe" not in out.stderr and "Exception ignored" not in out.stderr
    assert out.stdout


def test_no_info_chatter_by_default(tmp_path):
    """Only the result lines reach the terminal; ``-v`` adds the INFO messages."""
    photo = _photo(tmp_path / "p.jpg", 0)
    base = [sys.executable, "-m", "dad3dheads.cli.main"]
    argv = [
        "predict",
        str(photo),
        "--out",
        str(tmp_path / "o"),
        "--bbox",
        "60,40,130,160",
        "--no-progress",
        "--no-flip",
        "--focal",
        "500",
    ]
    quiet = subprocess.run(base + argv, capture_output=True, text=True, timeout=300)
    assert quiet.returncode == 0, quiet.stderr
    assert "INFO" not in quiet.stderr
    assert quiet.stdout.strip().splitlines()[-1].startswith("wrote 1 predictions")


def test_predict_dataset_and_score_print_results_on_stdout_and_progress_on_stderr(
    tmp_path, capsys, monkeypatch
):
    from dad3dheads.synth import SynthConfig, synthesize

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # bars are for terminals

    root = tmp_path / "d"
    synthesize(root, {"test": 3}, SynthConfig(width=96, height=96, antialias=1), progress=False)
    capsys.readouterr()
    sub = tmp_path / "sub.json"
    assert main(["predict-dataset", "--dataset", str(root), "--out", str(sub), "--no-flip"]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines() == [f"wrote {sub} (3 predictions)"]
    assert "predict: 100%" in err and "3/3" in err
    argv = ["benchmark", "score", "--dataset", str(root), "--submission", str(sub)]
    assert main([*argv, "--head-model", "open", "--workers", "1"]) == 0
    out, err = capsys.readouterr()
    assert "%|" not in out and "Traceback" not in err
    assert (
        main(["predict-dataset", "--dataset", str(root), "--out", str(sub), "--no-progress"]) == 0
    )
    assert "predict:" not in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, why",
    [
        (["benchmark", "score", "--gt", "g.json", "--submission", "s.json", "--head-model",
          "open", "--out", "{file}"], "exists and is not a folder"),
        (["benchmark", "make-gt", "--dataset", "d", "--split", "test", "--out", "{dir}"],
         "is a folder"),
        (["benchmark", "landmarks", "--gt", "g.json", "--out", "{file}"],
         "exists and is not a folder"),
        (["dataset", "import-landmarks", "--gt", "g.json", "--out", "{dir}"], "is a folder"),
    ],
)  # fmt: skip
def test_out_is_checked_before_reading_anything(argv, why, tmp_path, capsys):
    taken = tmp_path / "taken.json"
    taken.write_text("keep me")
    folder = tmp_path / "folder.json"
    folder.mkdir()
    argv = [a.format(file=taken, dir=folder) for a in argv]
    assert main(argv) == 1  # the inputs (g.json, d) do not exist: --out is refused first
    err = capsys.readouterr().err
    assert why in err and "--out" in err
    assert taken.read_text() == "keep me"


def test_score_json_is_alone_on_stdout(tmp_path, capsys):
    from dad3dheads.benchmark import save_ground_truth_npz
    from tests.benchmark.test_benchmark import make_gt, perfect
    from tests.helpers import open_topology

    topo = open_topology()
    gt = make_gt(3, seed=1)
    save_ground_truth_npz(gt, tmp_path / "gt.npz")
    (tmp_path / "sub.json").write_text(json.dumps({g.id: perfect(g, topo) for g in gt}))
    argv = ["benchmark", "score", "--gt", str(tmp_path / "gt.npz"), "--submission",
            str(tmp_path / "sub.json"), "--head-model", "open", "--workers", "1"]  # fmt: skip
    assert main([*argv, "--json", "--no-progress"]) == 0
    res = json.loads(capsys.readouterr().out)  # stdout is one JSON document
    assert set(res) >= {"overall", "subsets", "attributes", "counts"}
    assert res["counts"]["scored"] == 3 and res["counts"]["nme_reprojection"] == 3
    assert main([*argv, "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "{" not in out  # the summary alone, no JSON unless asked
