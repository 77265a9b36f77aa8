"""``dad3d predict clip.mp4 --out DIR``: every frame's heads, tracked and smoothed.

For a video ``NAME`` (its output name, as ``predict`` names an image's) this writes
into ``DIR``:

* ``NAME.jsonl``: one JSON object per frame, in order:
  ``{"frame": i, "time": seconds, "heads": [...]}``, each head
  ``{"track_id": k, "detected": bool, "missed": n, "pose_repaired": r, ...}``
  followed by the keys ``predict`` writes for a head of an image
  (:meth:`~dad3dheads.inference.HeadPrediction.to_json`): boxes, landmarks,
  rotation, Euler angles, camera, crop, parameters. ``detected`` says whether
  the detector confirmed the head on that frame (on its region or the whole
  frame; else it was followed from the previous frame's mesh); ``missed`` counts
  the frames in a row on which nothing confirmed it (0 normally: a head it keeps
  missing is still followed, and ends after ``max_missed``; :mod:`.tracking`);
  ``pose_repaired`` is ``null``, or ``"mirror"`` / ``"held"`` when the frame's
  rotation jumped further than a head turns and was repaired
  (:class:`~dad3dheads.video.smoothing.PoseContinuity`). With smoothing on
  (the default) the landmarks, rotation, Euler angles, translation and scale
  are the smoothed ones (:mod:`dad3dheads.video.smoothing`).
* ``NAME_overlay.mp4``: the video with each head's mesh wireframe, landmarks,
  face box, pose axes and track id drawn (``overlay=False``: not written).
* ``NAME_meshes/FRAME_TRACK.obj``: the mesh of each head on each frame, on
  request (``meshes=True``; ``FRAME`` six digits from 0, ``TRACK`` the id).

Everything is written under temporary names and renamed when the last frame is
done, the JSON Lines last: a video that fails to decode part way leaves no
output under the real names (and an earlier run's outputs as they were).
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np

from ..defaults import OVERLAY_SIZE
from ..errors import InputError
from ..io import atomic_path, staged_dir
from .io import Frame
from .smoothing import (
    DEFAULT_SMOOTHING,
    HeadSmoother,
    PoseContinuity,
    SmoothingParams,
    face_euler_deg,
)
from .tracking import Box, Track, Tracker, TrackerParams
from .verify import RegionVerifier

__all__ = ["VideoOptions", "VideoResult", "predict_video"]


@dataclass(frozen=True)
class VideoOptions:
    """How a video is processed.

    Attributes:
        tracker: detection cadence, matching and track ends (:class:`TrackerParams`).
        smoothing: the One Euro settings, or ``None`` for the raw per-frame
            predictions (``--smooth off``).
        overlay: write ``NAME_overlay.mp4``.
        overlay_size: the overlay video's shorter side at most (pixels; default 1080:
            a 4K clip's overlay is 1920 x 1080, drawn and encoded at that size, a quarter
            of the pixels); ``None``: the input's size. Crops and every coordinate in the
            JSON Lines stay in the input's full resolution.
        meshes: write ``NAME_meshes/FRAME_TRACK.obj``.
        progress: a progress bar with frames per second on stderr (only on a terminal).
        seed_boxes: head boxes ``[x, y, w, h]`` of the heads on the first frame
            (``--bbox``): they are tracked from there instead of detected.
    """

    tracker: TrackerParams = field(default_factory=TrackerParams)
    smoothing: SmoothingParams | None = DEFAULT_SMOOTHING
    overlay: bool = True
    overlay_size: int | None = OVERLAY_SIZE
    meshes: bool = False
    progress: bool = True
    seed_boxes: tuple[Box, ...] = ()


@dataclass
class VideoResult:
    """What a run did: the ``frames`` read, the video's ``fps``, the wall-clock
    ``seconds``, each track's first / last frame and count, the files written, and
    the seconds spent per stage (``timings``: decode, detect, predict, smooth, then
    write and overlay, which run in the writing thread beside the others)."""

    input: Path
    frames: int
    fps: float
    seconds: float
    tracks: list[dict[str, int]]
    files: list[Path]
    timings: dict[str, float]

    @property
    def frames_per_second(self) -> float:
        """Frames processed per wall-clock second."""
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "input": str(self.input),
            "frames": self.frames,
            "fps": round(self.fps, 4),
            "seconds": round(self.seconds, 3),
            "frames_per_second": round(self.frames_per_second, 2),
            "tracks": self.tracks,
            "files": [str(p) for p in self.files],
        }


class _Staged:
    """The run's outputs under temporary names beside their real ones: ``commit`` moves
    them into place (the meshes' folder whole, the JSON Lines last), ``discard`` removes
    them (:func:`~dad3dheads.io.atomic_path`, :func:`~dad3dheads.io.staged_dir`)."""

    def __init__(self, out_dir: Path, name: str, options: VideoOptions) -> None:
        self.jsonl = out_dir / f"{name}.jsonl"
        self.overlay = out_dir / f"{name}_overlay.mp4"
        self.meshes = out_dir / f"{name}_meshes"
        self.options = options
        self._meshes = staged_dir(self.meshes) if options.meshes else None
        self._jsonl = atomic_path(self.jsonl)
        self.stream: IO[bytes] = self._jsonl.tmp.open("wb")

    @property
    def meshes_tmp(self) -> Path:
        """The folder the meshes are written into (with ``options.meshes``)."""
        if self._meshes is None:
            raise RuntimeError("this run writes no meshes")
        return self._meshes.tmp

    def commit(self) -> list[Path]:
        self.stream.close()
        files = []
        if self._meshes is not None:
            files.append(self._meshes.commit())
        elif self.meshes.is_dir():
            shutil.rmtree(self.meshes)  # an earlier run's meshes would contradict the new JSON
        if self.options.overlay:
            files.append(self.overlay)
        else:
            self.overlay.unlink(missing_ok=True)
        self._jsonl.commit()
        return [self.jsonl, *files]

    def discard(self) -> None:
        self.stream.close()
        self._jsonl.discard()
        if self._meshes is not None:
            self._meshes.discard()


def predict_video(
    predictor: Any,
    path: str | Path,
    out_dir: str | Path,
    name: str | None = None,
    options: VideoOptions | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> VideoResult:
    """Track, predict and smooth every head of the video ``path``; write ``out_dir/NAME.*``.

    Args:
        predictor: an :class:`~dad3dheads.inference.Predictor` (its detector, test-time
            views and focal length are used as they are; one view, ``flip=False,
            shift=0``, is one network pass per head and frame).
        path: the video file (anything FFmpeg decodes).
        out_dir: the output folder (made if missing).
        name: the outputs' name (default: the file's stem).
        options: :class:`VideoOptions`.
        on_frame: called with each frame's index once it is predicted (its outputs are
            written in order behind it, by a thread of their own).

    Raises:
        InputError: naming the file, when it is not a video or a frame does not decode;
            nothing is then left under the output names.
    """
    path, out_dir = Path(path), Path(out_dir)
    options = options or VideoOptions()
    return _run(predictor, path, out_dir, name or path.stem, options, on_frame)


class _Reported(NamedTuple):
    """A head reported on a frame: its track, whether the detector confirmed it there, its
    (smoothed) prediction, and the repair of its rotation (``None``, ``"mirror"`` or
    ``"held"``: :class:`~dad3dheads.video.smoothing.PoseContinuity`)."""

    track: Track
    detected: bool
    head: Any
    repaired: str | None = None


def _head_vertex_index(predictor: Any) -> np.ndarray | None:
    """The head model's head vertices (the dataset's head box is their extent), if any."""
    assets = getattr(getattr(predictor, "model", None), "assets", None)
    head = getattr(assets, "vertex_sets", {}).get("head") if assets is not None else None
    return None if head is None else np.asarray(head, np.int64)


def _mesh_head_box(head: Any, index: np.ndarray | None) -> Box:
    """The head box of a prediction: the extent of its mesh's head vertices in the image."""
    v = np.asarray(head.vertices, np.float64)[:, :2]
    if index is not None:
        v = v[index]
    lo, hi = v.min(0), v.max(0)
    return (float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1]))


def _repair(head: Any, R: np.ndarray) -> Any:
    """``head`` with its rotation replaced by ``R`` (the view rotation corrected alike, the
    Euler angles recomputed)."""
    C = R @ np.asarray(head.rotation_matrix, np.float64).T
    return replace(
        head,
        rotation_matrix=R,
        rotation_view=C @ np.asarray(head.rotation_view, np.float64),
        euler_deg=face_euler_deg(R, head.face_frame),
    )


class _Follow:
    """One frame's heads: whole-frame detection when due, each followed head confirmed on
    its region, the tracker's jobs, one predictor call for all of them, the tracker's
    update, each track's pose check and smoothing; seconds per stage added to
    ``timings``."""

    def __init__(self, predictor: Any, options: VideoOptions, timings: dict[str, float]) -> None:
        self.predictor = predictor
        self.options = options
        self.timings = timings
        self.tracker = Tracker(options.tracker)
        self.tracker.seed(options.seed_boxes)
        self.smoothers: dict[int, HeadSmoother] = {}
        self.continuity: dict[int, PoseContinuity] = {}
        self.verifier = RegionVerifier(predictor.detector) if options.tracker.verify else None
        self.head_index = _head_vertex_index(predictor)

    def __call__(self, frame: Frame) -> list[_Reported]:
        image, index = frame.image, frame.index
        t0 = time.perf_counter()
        detections = None
        if self.tracker.needs_detection(index):
            detections = [(d.bbox, d.score, d.keypoints) for d in self.predictor.detect(image)]
        verify = None if self.verifier is None else self.verifier.for_frame(image)
        size = (int(image.shape[1]), int(image.shape[0]))
        jobs = self.tracker.plan(index, size, detections, verify)
        t1 = time.perf_counter()
        boxes = [j.box for j in jobs]
        found = self.predictor.predict(image, boxes=boxes, box_kind="head").heads if jobs else []
        head_boxes = [_mesh_head_box(h, self.head_index) for h in found]
        keep = self.tracker.observe(index, jobs, [h.landmarks_68 for h in found], head_boxes)
        t2 = time.perf_counter()
        heads = []
        for k in keep:
            track = jobs[k].track
            head = replace(found[k], score=track.score)  # the detector's, not the box's 1.0
            check = self.continuity.setdefault(track.id, PoseContinuity())
            R, repaired = check.check(frame.time, head.rotation_matrix)
            if repaired is not None:
                head = _repair(head, R)
            if self.options.smoothing is not None:
                if track.id not in self.smoothers:
                    self.smoothers[track.id] = HeadSmoother(self.options.smoothing)
                head = self.smoothers[track.id](frame.time, head)
            heads.append(_Reported(track, jobs[k].detected, head, repaired))
        live = {t.id for t in self.tracker.tracks}
        for state in (self.smoothers, self.continuity):
            for gone in [k for k in state if k not in live]:
                del state[gone]
        self.timings["detect"] += t1 - t0
        self.timings["predict"] += t2 - t1
        self.timings["smooth"] += time.perf_counter() - t2
        return heads


def _record(frame: Frame, heads: list[_Reported]) -> dict[str, Any]:
    """The frame's JSON Lines object."""
    return {
        "frame": frame.index,
        "time": round(frame.time, 6),
        "heads": [
            {
                "track_id": r.track.id,
                "detected": r.detected,
                "missed": r.track.missed,
                "pose_repaired": r.repaired,
            }
            | r.head.to_json()
            for r in heads
        ],
    }


class _Sink:
    """Writes each frame's outputs (its JSON line, meshes and overlay frame), in order, in a
    thread of its own: the drawing and encoding of one frame overlap the next frame's
    network, which runs on one core (the line kernels and FFmpeg's encoder release the
    GIL). ``put`` hands a frame over (waiting while ``depth`` frames are queued);
    ``close`` waits for the last one and closes the overlay video; an error in the thread
    is raised again by the next ``put`` or by ``close``; ``abort`` stops without
    finishing."""

    def __init__(
        self,
        staged: _Staged,
        faces: Any,
        fps: float,
        options: VideoOptions,
        timings: dict[str, float],
        depth: int = 4,
    ) -> None:
        import queue
        import threading

        from .overlay import FrameDrawer

        self.staged, self.faces, self.fps, self.options = staged, faces, fps, options
        self.timings = timings
        self.drawer = FrameDrawer(faces) if options.overlay else None
        self.writer: Any = None
        self._queue: queue.Queue[tuple[Frame, bytes, list[tuple[int, Any]]] | None] = queue.Queue(
            maxsize=depth
        )
        self._full = queue.Full
        self._error: BaseException | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._work, name="dad3d-video-sink", daemon=True)
        self._thread.start()

    def put(self, frame: Frame, line: bytes, heads: list[tuple[int, Any]]) -> None:
        while True:
            self._raise()
            try:
                self._queue.put((frame, line, heads), timeout=0.1)
                return
            except self._full:
                continue

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None or self._stop:
                continue  # drain: put() must never wait on a dead writer
            try:
                self._write(*item)
            except BaseException as exc:
                self._error = exc

    def _write(self, frame: Frame, line: bytes, heads: list[tuple[int, Any]]) -> None:
        from ..headmodel.export import save_obj
        from .io import VideoWriter

        t0 = time.perf_counter()
        self.staged.stream.write(line)
        if self.options.meshes:
            for track_id, head in heads:
                mesh = self.staged.meshes_tmp / f"{frame.index:06d}_{track_id}.obj"
                save_obj(mesh, head.mesh_vertices, self.faces)
        t1 = time.perf_counter()
        if self.drawer is not None:
            from .overlay import overlay_scale

            size = (int(frame.image.shape[1]), int(frame.image.shape[0]))
            scale = overlay_scale(size, self.options.overlay_size)
            drawn = self.drawer.draw(frame.image, heads, scale)
            if self.writer is None:
                self.writer = VideoWriter(
                    self.staged.overlay, self.fps, (drawn.shape[1], drawn.shape[0])
                )
            self.writer.write(drawn)
        self.timings["write"] += t1 - t0
        self.timings["overlay"] += time.perf_counter() - t1

    def close(self) -> None:
        """Wait for every frame to be written, then close the overlay video."""
        self._queue.put(None)
        self._thread.join()
        self._raise()
        if self.writer is not None:
            self.writer.close()

    def abort(self) -> None:
        """Stop writing and remove the overlay video's partial file."""
        self._stop = True
        self._queue.put(None)
        self._thread.join()
        if self.writer is not None:
            self.writer.abort()


def _run(
    predictor: Any,
    path: Path,
    out_dir: Path,
    name: str,
    options: VideoOptions,
    on_frame: Callable[[int], None] | None,
) -> VideoResult:
    """:func:`predict_video`'s work."""
    import orjson
    from tqdm import tqdm

    from .io import VideoReader

    out_dir.mkdir(parents=True, exist_ok=True)
    timings = dict.fromkeys(("decode", "detect", "predict", "smooth", "write", "overlay"), 0.0)
    follow = _Follow(predictor, options, timings)
    start = time.perf_counter()
    frames = 0
    with VideoReader(path) as video:
        staged = _Staged(out_dir, name, options)
        sink = _Sink(staged, predictor.faces, video.info.fps, options, timings)
        bar = tqdm(
            total=video.info.frames,
            unit="frame",
            desc=path.name,
            disable=None if options.progress else True,
            file=sys.stderr,
            dynamic_ncols=True,
        )
        try:
            clock = time.perf_counter()
            for frame in video:
                timings["decode"] += time.perf_counter() - clock
                heads = follow(frame)
                # the line is made here: the tracks change on the next frame
                line = orjson.dumps(_record(frame, heads)) + b"\n"
                sink.put(frame, line, [(r.track.id, r.head) for r in heads])
                frames += 1
                bar.update(1)
                if on_frame is not None:
                    on_frame(frame.index)
                clock = time.perf_counter()
            sink.close()
            files = staged.commit()
        except BaseException:
            sink.abort()
            staged.discard()
            raise
        finally:
            bar.close()
    if frames == 0:  # pragma: no cover - VideoReader raises first
        raise InputError(f"{path}: no frame decodes")
    return VideoResult(
        input=path,
        frames=frames,
        fps=video.info.fps,
        seconds=time.perf_counter() - start,
        tracks=follow.tracker.summaries(),
        files=files,
        timings=timings,
    )
