"""``dad3d predict clip.mp4`` end to end, on a clip the project's renderer makes with known
poses (tests/video/clip.py), with the shipped default model, one network pass per frame.

Head A turns left and right (yaw +-30 degrees over the 40 frames: a 141 degree/s peak at
30 frames/s, with 0.5 degree pose noise per frame); head B slides in from the right at
frame 18. Checked: A keeps one track id on every frame; B gets a new one, kept from when
it is found to the end; smoothing (the default One Euro settings) cuts A's frame-to-frame
jitter (standard deviation of the second difference over time) of the 68 landmarks at
least JITTER_LANDMARKS times and of the yaw at least JITTER_YAW times against
``--smooth off``, for a lag (cross-correlation peak, sub-frame) of at most MAX_LAG frames
behind the unsmoothed output; the unsmoothed yaw follows the rendered one. Measured here:
see the numbers printed with ``-s``.
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from dad3dheads.cli.main import main
from tests.video.clip import render_clip, write_clip
from tests.video.test_smoothing import jitter, lag_frames

WIDTH, HEIGHT, FRAMES, ENTER_AT, DETECT_EVERY = 320, 192, 40, 18, 5
#: the stated factors and lag (measured on this clip: 2.9x, 2.4x; 1.1 and 1.3 frames)
JITTER_LANDMARKS, JITTER_YAW, MAX_LAG = 2.4, 2.0, 2.0
FAST = ["--no-flip", "--shift", "0", "--no-progress"]


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    c = render_clip(WIDTH, HEIGHT, FRAMES, enter_at=ENTER_AT)
    path = tmp_path_factory.mktemp("clip") / "turn.mp4"
    write_clip(c, path)
    return c, path


def _predict(path, out, *extra):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["predict", str(path), "--out", str(out), "--detect-every", str(DETECT_EVERY),
                   *FAST, *extra])  # fmt: skip
    lines = (out / f"{path.stem}.jsonl").read_text().splitlines() if rc == 0 else []
    return rc, [json.loads(x) for x in lines], err.getvalue()


@pytest.fixture(scope="module")
def runs(clip, tmp_path_factory):
    import torch

    _, path = clip
    threads = torch.get_num_threads()
    off = _predict(path, tmp_path_factory.mktemp("off"), "--smooth", "off")
    on_dir = tmp_path_factory.mktemp("on")
    on = _predict(path, on_dir, "--meshes")
    assert torch.get_num_threads() == threads  # the video path's one thread is given back
    return off, on, on_dir


def _head_a(records):
    """A's heads (the left half of the picture), one per frame."""
    out = []
    for r in records:
        (a,) = [h for h in r["heads"] if h["bbox"][0] + h["bbox"][2] / 2 < WIDTH / 2]
        out.append(a)
    return out


def test_every_frame_is_written_with_its_time(runs, clip):
    (rc, records, _), (rc_on, records_on, _), out = runs
    assert rc == 0 and rc_on == 0
    assert [r["frame"] for r in records] == list(range(FRAMES))
    np.testing.assert_allclose([r["time"] for r in records], np.arange(FRAMES) / 30.0, atol=1e-4)
    head = records_on[0]["heads"][0]
    assert {"track_id", "detected", "missed", "bbox", "landmarks_68", "rotation_matrix",
            "euler_deg", "translation", "params"} <= set(head)  # fmt: skip
    assert (out / "turn_overlay.mp4").is_file()
    meshes = sorted((out / "turn_meshes").glob("*.obj"))
    assert len(meshes) == sum(len(r["heads"]) for r in records_on)
    assert meshes[0].name == f"000000_{head['track_id']}.obj"
    assert not list(out.glob(".*partial*"))
    from dad3dheads.video import VideoReader

    with VideoReader(out / "turn_overlay.mp4") as video:
        assert video.info.size == (WIDTH, HEIGHT) and sum(1 for _ in video) == FRAMES


def test_track_ids_stay_and_a_head_entering_gets_a_new_one(runs, clip):
    c, _ = clip
    for _, records, _ in runs[:2]:
        a_ids = {h["track_id"] for h in _head_a(records)}
        assert len(a_ids) == 1, "head A changed its track id"
        b = [[h["track_id"] for h in r["heads"] if h["bbox"][0] > WIDTH / 2] for r in records]
        assert not any(b[:ENTER_AT]), "a head on the right before B entered"
        first_in = int(np.argmax(c.b_frames))
        found = next(i for i, ids in enumerate(b) if ids)
        assert found <= first_in + DETECT_EVERY, "B not found by the first detection once in"
        b_ids = {i for ids in b[found:] for i in ids}
        assert all(len(ids) == 1 for ids in b[found:]) and len(b_ids) == 1
        assert b_ids.isdisjoint(a_ids)
        # the detector confirmed A on every frame (its region), so nothing was missed
        assert all(h["detected"] and h["missed"] == 0 for h in _head_a(records))
        assert all(h["pose_repaired"] is None for h in _head_a(records))


def test_smoothing_cuts_jitter_with_a_small_lag(runs, clip):
    c, _ = clip
    (_, off, _), (_, on, _), _ = runs
    a_off, a_on = _head_a(off), _head_a(on)
    lm_off = np.array([h["landmarks_68"] for h in a_off])
    lm_on = np.array([h["landmarks_68"] for h in a_on])
    yaw_off = np.array([h["euler_deg"]["yaw"] for h in a_off])
    yaw_on = np.array([h["euler_deg"]["yaw"] for h in a_on])
    f_lm, f_yaw = jitter(lm_off) / jitter(lm_on), jitter(yaw_off) / jitter(yaw_on)
    lag_yaw = lag_frames(yaw_on, yaw_off)
    lag_lm = lag_frames(lm_on[:, :, 0].mean(1), lm_off[:, :, 0].mean(1))
    raw_lag, raw_r = lag_frames(yaw_off, c.yaw), np.corrcoef(yaw_off, c.yaw)[0, 1]
    print(
        f"\njitter cut: landmarks {f_lm:.2f}x, yaw {f_yaw:.2f}x; lag: yaw {lag_yaw:.2f}, "
        f"landmarks {lag_lm:.2f} frames; raw yaw vs rendered: lag {raw_lag:.2f}, r = {raw_r:.3f}"
    )
    assert f_lm >= JITTER_LANDMARKS and f_yaw >= JITTER_YAW
    assert 0 <= lag_yaw <= MAX_LAG and 0 <= lag_lm <= MAX_LAG
    # the network sees the turn: the unsmoothed yaw follows the rendered pose, without lag
    assert raw_r > 0.95 and abs(raw_lag) < 0.5
    # the smoothed rotation is still a rotation
    R = np.array([h["rotation_matrix"] for h in a_on])
    np.testing.assert_allclose(
        R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-5
    )


def test_a_broken_video_is_reported_by_name_and_the_other_inputs_go_on(clip, tmp_path):
    from PIL import Image

    c, path = clip
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(path.read_bytes()[:3000])
    photo = tmp_path / "still.png"
    Image.fromarray(c.frames[0]).save(photo)
    out = tmp_path / "out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["predict", str(bad), str(photo), "--out", str(out), *FAST])
    assert rc == 1 and f"{bad}: cannot read as a video" in err.getvalue()
    assert sorted(p.name for p in out.iterdir()) == [
        "still.json",
        "still_0.obj",
        "still_overlay.png",
    ]
    assert len(json.loads((out / "still.json").read_text())["heads"]) == 1


def test_a_failure_while_writing_leaves_nothing_and_an_earlier_run_as_it_was(
    clip, tmp_path, monkeypatch
):
    from dad3dheads.inference import Predictor
    from dad3dheads.video import VideoOptions, predict_video
    from dad3dheads.video.overlay import FrameDrawer

    _, path = clip
    out = tmp_path / "out"
    out.mkdir()
    (out / "turn.jsonl").write_text("earlier\n")
    predictor = Predictor.load(flip=False, shift=0)
    calls = []

    def broken(self, image, heads, scale=1.0):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("disk full")
        return image

    monkeypatch.setattr(FrameDrawer, "draw", broken)  # fails in the writing thread
    with pytest.raises(RuntimeError, match="disk full"):
        predict_video(predictor, path, out, options=VideoOptions(progress=False))
    assert sorted(p.name for p in out.iterdir()) == ["turn.jsonl"]
    assert (out / "turn.jsonl").read_text() == "earlier\n"


def test_the_overlay_is_written_at_most_overlay_size_and_the_json_stays_full_size(
    clip, runs, tmp_path
):
    """A large clip's overlay is reduced (shorter side <= --overlay-size), its heads drawn
    where they are; the JSON Lines keep the input's pixels (the same as a full-size run)."""
    from dad3dheads.video import VideoReader

    _, path = clip
    rc, records, err = _predict(path, tmp_path, "--overlay-size", "96")
    assert rc == 0, err
    with VideoReader(tmp_path / "turn_overlay.mp4") as video:
        assert video.info.size == (160, 96)
        small = next(iter(video)).image
    # the smoothed run at full size (runs[1], its folder runs[2]) is the same settings
    with VideoReader(runs[2] / "turn_overlay.mp4") as video:
        big = next(iter(video)).image
    assert [len(r["heads"]) for r in records] == [len(r["heads"]) for r in runs[1][1]]
    np.testing.assert_allclose(
        records[0]["heads"][0]["landmarks_68"], runs[1][1][0]["heads"][0]["landmarks_68"]
    )
    # the drawing lands where it does at full size: the reduced overlay is the full one
    # reduced, within codec noise
    from PIL import Image

    reduced = np.asarray(Image.fromarray(big).resize((160, 96), Image.Resampling.BOX))
    assert np.abs(reduced.astype(float) - small.astype(float)).mean() < 8.0
