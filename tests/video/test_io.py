"""Video files through PyAV: what is written reads back (size, count, times, pixels), an odd
size is padded, a failed write leaves nothing, and a file that is not a video, or breaks
part way, is an InputError naming it."""

from __future__ import annotations

import numpy as np
import pytest

from dad3dheads.errors import InputError
from dad3dheads.video import VideoReader, VideoWriter


def frames(n: int, w: int, h: int) -> list[np.ndarray]:
    """Smooth moving gradients (what a video codec keeps well)."""
    yy, xx = np.mgrid[0:h, 0:w]
    return [
        np.stack([(xx + 4 * i) % 256, (yy + 2 * i) % 256, np.full_like(xx, 128)], -1).astype(
            np.uint8
        )
        for i in range(n)
    ]


def test_written_frames_read_back(tmp_path):
    path = tmp_path / "a.mp4"
    src = frames(12, 64, 48)
    with VideoWriter(path, 25.0, (64, 48)) as w:
        for f in src:
            w.write(f)
    assert path.is_file() and not list(tmp_path.glob(".*partial"))
    with VideoReader(path) as video:
        assert video.info.size == (64, 48) and video.info.fps == pytest.approx(25.0)
        got = list(video)
    assert [f.index for f in got] == list(range(12))
    np.testing.assert_allclose([f.time for f in got], np.arange(12) / 25.0, atol=1e-6)
    # lossy, but close: the mean error of a few grey levels
    assert (
        np.mean([np.abs(a.image.astype(int) - b).mean() for a, b in zip(got, src, strict=True)]) < 6
    )


def test_an_odd_size_is_padded_to_even(tmp_path):
    path = tmp_path / "odd.mp4"
    with VideoWriter(path, 30.0, (33, 21)) as w:
        for f in frames(3, 33, 21):
            w.write(f)
    with VideoReader(path) as video:
        assert next(iter(video)).image.shape == (22, 34, 3)


def test_a_failed_write_leaves_nothing(tmp_path):
    path = tmp_path / "b.mp4"
    with pytest.raises(InputError, match="frame 1 is"), VideoWriter(path, 30.0, (32, 32)) as w:
        w.write(frames(1, 32, 32)[0])
        w.write(np.zeros((16, 16, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_not_a_video_is_named(tmp_path):
    bad = tmp_path / "notes.mp4"
    bad.write_bytes(b"this is not a video at all" * 10)
    with pytest.raises(InputError, match=f"{bad}: cannot read as a video"):
        VideoReader(bad)
    with pytest.raises(InputError, match="no such file"):
        VideoReader(tmp_path / "missing.mp4")


def test_a_truncated_video_is_named(tmp_path):
    path = tmp_path / "c.mp4"
    with VideoWriter(path, 30.0, (64, 48)) as w:
        for f in frames(30, 64, 48):
            w.write(f)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(path.read_bytes()[:2000])  # the MP4's index (at its end) is gone
    with pytest.raises(InputError, match=f"{cut}: cannot read as a video"):
        VideoReader(cut)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("where", ["scattered", "run"])
def test_a_bit_flipped_video_is_named_never_a_crash(tmp_path, seed, where):
    """Issue 36, S4: an mp4 with 200 bytes flipped raised AttributeError (no codec context):
    200 bytes flipped, scattered or in one run (the header's end, 1,500 bytes in, did it)."""
    path = tmp_path / "v.mp4"
    with VideoWriter(path, 25.0, (64, 48)) as w:
        for f in frames(20, 64, 48):
            w.write(f)
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(seed)
    if where == "run":
        start = 1500 + 50 * seed if seed < 2 else int(rng.integers(0, len(data) - 200))
        picks = range(start, min(start + 200, len(data)))
    else:
        picks = rng.choice(len(data), size=min(200, len(data)), replace=False)
    for i in picks:
        data[i] ^= 0xFF
    bad = tmp_path / "flipped.mp4"
    bad.write_bytes(bytes(data))
    try:
        with VideoReader(bad) as r:
            n = sum(1 for _ in r)
        assert n > 0  # some damage decodes, with some frames
    except InputError as exc:
        assert str(bad) in str(exc)
