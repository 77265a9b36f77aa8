import json
import re

from dad3dheads.cli.main import main


def test_demo_runs_every_step_and_writes_the_report(tiny_checkpoint, tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--test", "3", "--checkpoint", str(tiny_checkpoint),
            "--workers", "1"]  # fmt: skip
    assert main(argv) == 0
    page = (out / "report.html").read_text()
    images = re.findall(r'<img src="([^"]+)"', page)
    assert len(images) >= 3 and all((out / p).is_file() for p in images)
    assert "astronaut.png" in page and "grace_hopper.jpg" in page
    for name in ("astronaut", "grace_hopper"):
        assert (out / "photos_out" / f"{name}.json").is_file()
        assert (out / "photos_out" / f"{name}_overlay.png").is_file()
    assert (out / "benchmark" / "results.json").is_file()
    summary = json.loads((out / "demo.json").read_text())
    assert summary["benchmark"]["nme_reprojection"] > 0 and len(summary["steps"]) == 5
    assert set(summary["photos"]) == {"astronaut.png", "grace_hopper.jpg"}
    assert "Reprojection NME" in page or "NME" in page
    # the sections, the benchmark's tables written from its result (not from tables.md)
    for title in (
        "Benchmark on the synthetic test split",
        "Plots",
        "Synthetic test samples (ground truth)",
        "Steps",
    ):
        assert f"<h2>{title}</h2>" in page
    assert "<h3>Overall and the paper&#x27;s subsets (Table 4 layout)</h3>" in page
    assert "Topology <code>open</code>" in page
    steps = [s["step"] for s in summary["steps"]]
    assert steps == ["synthesise", "sample sheet", "predict the test split", "score",
                     "predict on photos"]  # fmt: skip
    assert all(s["command"].startswith("dad3d ") and s["rc"] == 0 for s in summary["steps"])
    printed = capsys.readouterr().out
    assert "== synthesise: dad3d synth --out" in printed and "wrote 2 predictions" in printed
    # a second run into the same folder must be asked for
    assert main(argv) == 1
    assert "--overwrite" in capsys.readouterr().err
