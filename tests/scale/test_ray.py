"""``--ray``: the same outputs as the local run, on a local Ray cluster of 2 workers, and
a run killed part-way and started again finishes the rest without redoing an image."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from dad3dheads.cli.main import main

ray = pytest.importorskip("ray", reason="the [scale] extra (ray[data]) is not installed")

REPO = Path(__file__).resolve().parents[2]


def _photos(folder: Path, count: int) -> Path:
    """``count`` real photos of faces: the two public-domain portraits, mirrored, cropped
    and scaled in turn (each a different image, each with one face)."""
    import matplotlib.cbook
    import skimage.data

    grace = np.asarray(
        Image.open(matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False))
    )
    bases = [np.asarray(skimage.data.astronaut()), grace]
    folder.mkdir()
    for k in range(count):
        img = bases[k % 2]
        if (k // 2) % 2:
            img = img[:, ::-1]
        h, w = img.shape[:2]
        cut = 8 * (k // 4)
        img = np.ascontiguousarray(img[cut : h - cut // 2, cut // 2 : w - cut])
        scale = 1.0 - 0.05 * (k % 3)
        pil = Image.fromarray(img).resize((int(img.shape[1] * scale), int(img.shape[0] * scale)))
        pil.save(folder / f"face_{k:02d}.png")
    return folder


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if not p.name.startswith(".")}


def _stamps(folder: Path) -> dict[str, tuple[int, int]]:
    """Each output file's inode and modification time: a file written again changes both
    (the writer moves a new file onto the name)."""
    return {
        p.name: (p.stat().st_ino, p.stat().st_mtime_ns)
        for p in folder.iterdir()
        if not p.name.startswith(".")
    }


@pytest.fixture(scope="module")
def cluster():
    """One local Ray cluster of 2 CPUs for the module's library calls."""
    from dad3dheads.scale import start_ray

    start_ray("local", 2)
    yield
    ray.shutdown()


def test_ray_predict_equals_the_local_run_and_resumes(tmp_path, cluster):
    from dad3dheads.scale import MANIFEST, PredictorSpec, predict_ray

    photos = _photos(tmp_path / "photos", 6)
    assert main(["predict", str(photos), "--out", str(tmp_path / "local"), "--no-progress"]) == 0
    spec = PredictorSpec(settings={"torch_threads": 1, "device": "cpu"})
    out = tmp_path / "ray"
    report = predict_ray([photos], out, spec, workers=2, batch_size=2, progress=False)
    assert len(report.written) == 6 and not report.failed and not report.skipped
    local, remote = _files(tmp_path / "local"), _files(out)
    assert local.keys() == remote.keys() and len(local) == 18  # JSON, mesh, overlay each
    assert all(local[k] == remote[k] for k in local), "a Ray output differs from the local run"
    assert json.loads((out / "face_00.json").read_bytes())["heads"], "no head found"

    # started again after a loss: two images gone, one with its overlay only missing
    for name in ("face_01.json", "face_04_overlay.png", "face_04.json", "face_05_overlay.png"):
        (out / name).unlink()
    before = _stamps(out)
    report = predict_ray([photos], out, spec, workers=2, batch_size=2, progress=False)
    assert sorted(Path(r["input"]).name for r in report.written) == [
        "face_01.png",
        "face_04.png",
        "face_05.png",
    ]
    assert len(report.skipped) == 3
    after = _stamps(out)
    for name in ("face_00", "face_02", "face_03"):  # finished before: not written again
        for f in (f"{name}.json", f"{name}_0.obj", f"{name}_overlay.png"):
            assert after[f] == before[f], f"{f} was written again"
    assert _files(out) == local

    # another model into the same folder: refused, nothing mixed in
    other = PredictorSpec("fast", {"torch_threads": 1, "device": "cpu"})
    with pytest.raises(Exception, match="another model or other settings"):
        predict_ray([photos], out, other, workers=2, progress=False)
    assert (out / MANIFEST).is_file()


def test_ray_predict_dataset_equals_the_local_submission_and_resumes(
    tmp_path, cluster, monkeypatch
):
    import dad3dheads.inference.dataset as dataset
    from dad3dheads.scale import predict_dataset_ray

    root = tmp_path / "ds"
    synth = ["synth", "--out", str(root), "--test", "6", "--seed", "7", "--size", "128", "128"]
    assert main([*synth, "--no-progress"]) == 0
    local = tmp_path / "local.json"
    predict = ["predict-dataset", "--dataset", str(root), "--out", str(local)]
    assert main([*predict, "--batch-size", "4", "--no-progress"]) == 0
    out = tmp_path / "ray.json"
    parts = tmp_path / "ray.json.parts"

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt  # stopped after the parts, before the submission

    monkeypatch.setattr(dataset, "write_submission", stopped)
    with pytest.raises(KeyboardInterrupt):
        predict_dataset_ray(None, root, "test", out, workers=2, batch_size=4, progress=False)
    monkeypatch.undo()
    assert sorted(p.name for p in parts.glob("part-*")) == ["part-000000.json", "part-000001.json"]
    assert not out.exists()
    # started again with the second part lost: only it is predicted again
    (parts / "part-000001.json").unlink()
    first = json.loads((parts / "part-000000.json").read_bytes())
    marked = next(iter(first))
    first[marked]["rotation_matrix"][0][0] = 0.5  # not a prediction: proves it is kept
    (parts / "part-000000.json").write_text(json.dumps(first))
    sub = predict_dataset_ray(None, root, "test", out, workers=2, batch_size=4, progress=False)
    assert sub[marked]["rotation_matrix"][0][0] == 0.5 and not parts.exists()
    want = json.loads(local.read_bytes())
    sub[marked]["rotation_matrix"][0][0] = want[marked]["rotation_matrix"][0][0]
    assert list(sub) == list(want) and sub == want  # the split's order, the local numbers
    # a fresh run gives the local file byte for byte
    out.unlink()
    predict_dataset_ray(None, root, "test", out, workers=2, batch_size=4, progress=False)
    assert out.read_bytes() == local.read_bytes()


def test_a_killed_ray_run_finishes_the_rest_without_redoing_an_image(tmp_path):
    photos = _photos(tmp_path / "photos", 16)
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "dad3dheads.cli.main",
        "predict",
        str(photos),
        "--out",
        str(out),
        "--ray",
        "--ray-workers",
        "2",
        "--batch-size",
        "1",
        "--no-progress",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.Popen(
        cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 300
        while len(list(out.glob("*_overlay.png"))) < 3:
            assert proc.poll() is None, "the run ended before it could be stopped"
            assert time.monotonic() < deadline, "no image written in 300 s"
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and the cluster it started
        proc.wait()
    done = [p.name[: -len("_overlay.png")] for p in out.glob("*_overlay.png")]
    assert 3 <= len(done) < 16, "the run was not stopped part-way"
    before = _stamps(out)
    rerun = subprocess.run(
        [*cmd[:-1], "--json"], env=env, capture_output=True, text=True, timeout=600
    )
    assert rerun.returncode == 0, rerun.stderr
    report = json.loads(rerun.stdout)
    redone = {Path(w["input"]).stem for w in report["written"]} & set(done)
    assert not redone, f"predicted again: {sorted(redone)}"
    assert (
        len(report["skipped"]) >= len(done)
        and len(report["written"]) + len(report["skipped"]) == 16
    )
    after = _stamps(out)
    for name in done:
        for f in (f"{name}.json", f"{name}_0.obj", f"{name}_overlay.png"):
            assert after[f] == before[f], f"{f} was written again"
    assert len(list(out.glob("face_*.json"))) == 16
