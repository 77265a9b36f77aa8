"""``dad3d predict`` on a real photo's head turning: frontal -> full profile (88 degrees) ->
back -> the other profile -> back -> down -> up -> a fast half turn
(:data:`dad3dheads.synth.clip.TURN_AND_NOD`), rendered by the profiling renderer from
matplotlib's ``grace_hopper.jpg`` (a real photo; its 68 landmarks from the default model),
with the exact pose of every frame.

Checked, for the default model and ``--fast``: one track id on every frame and never two
heads; yaw and pitch errors against the exact pose per yaw band; the smoothed yaw's
frame-to-frame jitter. Measured figures print with ``-s``.
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from dad3dheads.cli.main import main

#: acceptance bounds, degrees (mean absolute error per band of the exact |yaw|). Measured
#: on this 256 x 300 clip (2026-12-25): default 2.7 / 9.4 / 32.7, --fast 3.6 / 14.2 / 32.9,
#: pitch 4.9 / 3.7. Beyond 60 degrees both models read the rendered profile (its far cheek
#: guessed, the face about 100 px tall) as 30 degrees less turned than it is; on the same
#: clip at the photo's full 512 x 600 --fast gives 3.4 / 7.7 / 8.1, and on AFLW's real
#: validation faces the shipped models' yaw MAE is 5-11 degrees per band (docs/results.md).
#: These bounds guard that, not the tracker, which the ids check
MAX_YAW_MAE = {(0, 30): 6.0, (30, 60): 15.0, (60, 95): 35.0}
MAX_PITCH_MAE = 8.0
#: the smoothed yaw's jitter (std of its second difference, degrees) at most this many
#: times the exact pose's own (the schedule's turns and the fast half turn)
MAX_JITTER_RATIO = 2.0


@pytest.fixture(scope="module")
def turning(tmp_path_factory):
    import matplotlib.cbook
    from PIL import Image

    from dad3dheads.data.images import load_rgb
    from dad3dheads.inference import Predictor
    from dad3dheads.synth.clip import turning_clip
    from dad3dheads.video import VideoWriter

    photo = load_rgb(matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False))
    photo = np.asarray(Image.fromarray(photo).resize((256, 300), Image.Resampling.LANCZOS))
    (head,) = Predictor.load(flip=False).predict(photo).heads
    clip = turning_clip(photo, head.landmarks_68, fps=12.0)
    path = tmp_path_factory.mktemp("real") / "turn.mp4"
    with VideoWriter(path, clip.fps, (photo.shape[1], photo.shape[0])) as w:
        for f in clip.frames:
            w.write(f)
    return clip, path


def _run(path, out, *extra):
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        rc = main(["predict", str(path), "--out", str(out), "--no-progress", *extra])
    assert rc == 0, text.getvalue()
    return [json.loads(line) for line in (out / "turn.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("mode", ["default", "fast"])
def test_one_id_in_every_frame_and_the_pose_follows(turning, mode, tmp_path):
    clip, path = turning
    records = _run(path, tmp_path / mode, *(["--fast"] if mode == "fast" else []))
    assert [r["frame"] for r in records] == list(range(len(clip.frames)))
    counts = [len(r["heads"]) for r in records]
    ids = {h["track_id"] for r in records for h in r["heads"]}
    assert max(counts) == 1, f"frames with 2 heads: {[i for i, c in enumerate(counts) if c > 1]}"
    assert min(counts) == 1, f"frames without a head: {[i for i, c in enumerate(counts) if not c]}"
    assert ids == {1}, f"track ids {sorted(ids)}"
    yaw = np.array([r["heads"][0]["euler_deg"]["yaw"] for r in records])
    pitch = np.array([r["heads"][0]["euler_deg"]["pitch"] for r in records])
    true_yaw, true_pitch = clip.pose_deg[:, 0], clip.pose_deg[:, 1]
    band = np.abs(true_yaw)
    lines = []
    for (lo, hi), bound in MAX_YAW_MAE.items():
        m = (band >= lo) & (band < hi)
        mae = float(np.abs(yaw - true_yaw)[m].mean())
        lines.append(f"|yaw| {lo}-{hi}: {m.sum()} frames, yaw MAE {mae:.1f}")
        assert mae <= bound, lines[-1]
    pitch_mae = float(np.abs(pitch - true_pitch).mean())
    ratio = float(np.diff(yaw, 2).std() / np.diff(true_yaw, 2).std())
    repaired = sum(r["heads"][0]["pose_repaired"] is not None for r in records)
    print(f"\n{mode}: {'; '.join(lines)}; pitch MAE {pitch_mae:.1f}; jitter x{ratio:.2f}; "
          f"repaired {repaired}")  # fmt: skip
    assert pitch_mae <= MAX_PITCH_MAE
    assert ratio <= MAX_JITTER_RATIO
