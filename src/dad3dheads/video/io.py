"""Reading and writing video files through PyAV (the ``av`` package, FFmpeg inside its wheel).

PyAV ships its own FFmpeg libraries, so decoding and encoding need nothing from
the system: an ``.mp4`` / ``.mov`` / ``.mkv`` / ``.webm`` / ``.avi`` in any
codec FFmpeg reads decodes the same on every machine. ``av`` is imported when
a video is opened, never when this module is imported (``dad3d --help`` stays
fast).

* :class:`VideoReader`: the frames of a file as ``(H, W, 3)`` uint8 RGB, each
  with its index and presentation time in seconds; a file that is not a video,
  or that stops decoding part way, is an :class:`~dad3dheads.errors.InputError`
  naming it.
* :class:`VideoWriter`: RGB frames to an H.264 ``.mp4`` (MPEG-4 Part 2 where
  the H.264 encoder is missing), written to a temporary name beside the target
  and renamed into place by :meth:`VideoWriter.close`; :meth:`VideoWriter.abort`
  (or leaving the ``with`` block by an exception) removes it, so a failed run
  never leaves a half-written video under the real name.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import Any, cast

import numpy as np

from ..errors import InputError
from ..io import Staged, atomic_path

__all__ = ["VIDEO_SUFFIXES", "Frame", "VideoInfo", "VideoReader", "VideoWriter"]

#: the file suffixes ``dad3d predict`` treats as videos
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm")
#: the frame rate assumed when a file states none
FALLBACK_FPS = 30.0


@dataclass(frozen=True)
class Frame:
    """One decoded frame: its 0-based ``index`` in decoding order, its presentation
    ``time`` in seconds from the stream's start, and the ``(H, W, 3)`` uint8 RGB image
    (the file's display rotation applied)."""

    index: int
    time: float
    image: np.ndarray


@dataclass(frozen=True)
class VideoInfo:
    """What the container says before decoding: the coded frame ``size`` ``(W, H)``
    (a frame the file says to show turned a quarter is yielded turned: its size is
    then ``(H, W)``), the average frame rate ``fps`` (frames per second), the ``frames``
    count when the container states one (``None`` otherwise: some streams only
    know it at the end), and the codec's name."""

    size: tuple[int, int]
    fps: float
    frames: int | None
    codec: str


def _open_error(path: Path, exc: BaseException) -> InputError:
    """An ``InputError`` naming ``path`` for what FFmpeg said about it."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return InputError(f"{path}: cannot read as a video ({text})")


class VideoReader:
    """The frames of a video file, decoded one at a time (``with`` closes the file).

    >>> with VideoReader("clip.mp4") as video:
    ...     for frame in video:
    ...         frame.index, frame.time, frame.image.shape

    Only the first video stream is read; audio is ignored. Raises
    :class:`~dad3dheads.errors.InputError` naming the file when it is missing, is
    not a video, has no video stream, or a frame cannot be decoded.
    """

    def __init__(self, path: str | Path) -> None:
        import av

        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such file")
        try:
            self._container: Any = av.open(str(self.path), mode="r")
        except (av.error.FFmpegError, OSError, ValueError) as exc:
            raise _open_error(self.path, exc) from None
        if not self._container.streams.video:
            self._container.close()
            raise InputError(f"{self.path}: cannot read as a video (it holds no video stream)")
        self._stream = self._container.streams.video[0]
        # FFmpeg's own frame threads: decoding a 640 x 480 H.264 frame takes ~1-2 ms,
        # and more threads only take cores from the network on a small machine
        self._stream.thread_type = "AUTO"
        self._stream.thread_count = 1
        rate = self._stream.average_rate or self._stream.guessed_rate
        fps = float(rate) if rate else 0.0
        self._fps = fps if math.isfinite(fps) and fps > 0 else FALLBACK_FPS
        ctx = self._stream.codec_context
        if ctx is None:  # a damaged header: FFmpeg found no decoder for the stream
            self._container.close()
            raise InputError(f"{self.path}: cannot read as a video (no decoder for its stream)")
        width, height = int(ctx.width), int(ctx.height)
        if width <= 0 or height <= 0:
            self._container.close()
            raise InputError(f"{self.path}: cannot read as a video (its frames have no size)")
        frames = int(self._stream.frames or 0)
        self.info = VideoInfo(
            size=(width, height),
            fps=self._fps,
            frames=frames if frames > 0 else _frames_from_duration(self._stream, self._fps),
            codec=str(ctx.name),
        )

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the file (again is harmless)."""
        self._container.close()

    def __iter__(self) -> Iterator[Frame]:
        import av

        index = 0
        start: float | None = None
        decoded = self._container.decode(self._stream)
        while True:
            try:
                frame = next(decoded)
            except StopIteration:
                break
            except (av.error.FFmpegError, OSError, ValueError) as exc:
                text = " ".join(str(exc).split()) or type(exc).__name__
                raise InputError(
                    f"{self.path}: frame {index} cannot be decoded ({text}); "
                    f"{index} frames were read"
                ) from None
            t = frame.time
            if t is None or not math.isfinite(t):
                t = index / self._fps
            if start is None:
                start = float(t)
            image = _upright(frame.to_ndarray(format="rgb24"), getattr(frame, "rotation", 0))
            yield Frame(index=index, time=float(t) - start, image=image)
            index += 1
        if index == 0:
            raise InputError(f"{self.path}: cannot read as a video (no frame decodes)")


def _upright(image: np.ndarray, rotation: Any) -> np.ndarray:
    """``image`` turned as the file's display matrix says (phones store portrait video
    landscape): ``rotation`` is PyAV's ``VideoFrame.rotation``, the display matrix's
    counter-clockwise angle in degrees, by which FFmpeg's autorotation turns the
    picture: ``np.rot90``'s ``rotation / 90`` counter-clockwise quarter turns."""
    try:
        quarter = round(float(rotation or 0.0) / 90.0) % 4
    except (TypeError, ValueError):
        return image
    return image if quarter == 0 else np.ascontiguousarray(np.rot90(image, k=quarter))


def _frames_from_duration(stream: Any, fps: float) -> int | None:
    """The frame count estimated from the stream's duration (``None`` if it has none)."""
    if stream.duration is None or stream.time_base is None:
        return None
    seconds = float(stream.duration * stream.time_base)
    return max(1, round(seconds * fps)) if seconds > 0 else None


class VideoWriter(Staged):
    """RGB frames to a video file, made whole or not at all.

    Args:
        path: the video to write (``.mp4``; the container is MP4 whatever the suffix).
        fps: frames per second (stored as a fraction with a denominator of at most 1001).
        size: ``(W, H)`` of every frame. H.264 in 4:2:0 needs even sides: an odd
            width or height is padded by one pixel (the last column / row repeated).
        quality: the H.264 constant rate factor (0 best, 51 worst; 23 is FFmpeg's
            default and looks the same as the source at this size).
        preset: libx264's speed preset (default ``veryfast`` up to 1280 x 720 pixels,
            ``ultrafast`` above: a 1080p frame in about half the time, a larger file).

    Frames go to a temporary file beside ``path`` (:func:`~dad3dheads.io.atomic_path`);
    :meth:`close` flushes the encoder and moves it to ``path``; :meth:`abort` removes it.
    As a context manager (:class:`~dad3dheads.io.Staged`) it closes on success and aborts
    on an exception.
    """

    def __init__(
        self,
        path: str | Path,
        fps: float,
        size: tuple[int, int],
        quality: int = 23,
        preset: str | None = None,
    ) -> None:
        import av

        self.path = Path(path)
        width, height = (int(v) for v in size)
        if width <= 0 or height <= 0:
            raise InputError(f"{self.path}: a video needs a positive size, got {size}")
        if not (math.isfinite(fps) and fps > 0):
            raise InputError(f"{self.path}: a video needs a positive frame rate, got {fps}")
        self.size = (width, height)
        self._padded = (width + width % 2, height + height % 2)
        self._file = atomic_path(self.path)
        try:
            self._container: Any = av.open(str(self._file.tmp), mode="w", format="mp4")
        except BaseException:
            self._file.discard()
            raise
        codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        rate = Fraction(fps).limit_denominator(1001)
        self._stream: Any = cast(Any, self._container.add_stream(codec, rate=rate))
        self._stream.width, self._stream.height = self._padded
        self._stream.pix_fmt = "yuv420p"
        if codec == "libx264":
            # veryfast: a 640 x 480 frame in ~3 ms on one core, files ~1.5x ultrafast's
            # size; above 720p ultrafast, else a 1080p frame's ~30 ms would set the pace
            if preset is None:
                preset = "veryfast" if width * height <= 1280 * 720 else "ultrafast"
            self._stream.options = {"preset": preset, "crf": str(int(quality))}
        else:
            self._stream.bit_rate = 4_000_000
        self._stream.thread_count = 1
        self.frames = 0
        self._closed = False

    def commit(self) -> Path:
        """:meth:`close` (the :class:`~dad3dheads.io.Staged` protocol)."""
        return self.close()

    def discard(self) -> None:
        """:meth:`abort` (the :class:`~dad3dheads.io.Staged` protocol)."""
        self.abort()

    def write(self, image: np.ndarray) -> None:
        """Append one ``(H, W, 3)`` uint8 RGB frame of the writer's size."""
        import av

        image = np.asarray(image)
        if image.shape != (self.size[1], self.size[0], 3) or image.dtype != np.uint8:
            raise InputError(
                f"{self.path}: frame {self.frames} is {image.shape} {image.dtype}; expected "
                f"({self.size[1]}, {self.size[0]}, 3) uint8"
            )
        if self._padded != self.size:
            image = np.pad(
                image,
                ((0, self._padded[1] - self.size[1]), (0, self._padded[0] - self.size[0]), (0, 0)),
                mode="edge",
            )
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> Path:
        """Flush the encoder, close the file and move it to ``path``; returns ``path``."""
        if self._closed:
            return self.path
        try:
            for packet in self._stream.encode(None):
                self._container.mux(packet)
            self._container.close()
        except BaseException:
            self.abort()
            raise
        self._closed = True
        return self._file.commit()

    def abort(self) -> None:
        """Stop without writing ``path``: the partial file goes."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):  # the partial file goes either way
            self._container.close()
        self._file.discard()
