"""``dad3d predict clip.mp4 --out DIR``: the video inputs of ``predict``.

``cli/predict_cmd.py`` sends each input whose suffix is a video's
(:data:`VIDEO_SUFFIXES`) here; the flags below only concern videos. The work is
:func:`dad3dheads.video.predict_video` (imported when a video is predicted:
building the parser imports no numpy, torch or PyAV).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..defaults import OVERLAY_SIZE
from ..errors import InputError
from ._args import int_at_least

__all__ = ["VIDEO_SUFFIXES", "add_video_arguments", "is_video", "run_videos"]

#: the suffixes read as videos (the same as :data:`dad3dheads.video.VIDEO_SUFFIXES`;
#: repeated here so that the parser imports nothing of the video package)
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm")
#: the defaults of :class:`dad3dheads.video.TrackerParams` (checked by a test)
DETECT_EVERY, MAX_MISSED = 5, 30


def is_video(path: Path) -> bool:
    """Whether ``predict`` reads ``path`` as a video (by its suffix)."""
    return path.suffix.lower() in VIDEO_SUFFIXES


def add_video_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags for video inputs (``--detect-every``, ``--max-missed``, ``--smooth``,
    ``--meshes``, ``--no-overlay``) as an argument group of ``predict``."""
    g = parser.add_argument_group(
        f"video inputs ({' '.join(VIDEO_SUFFIXES)})",
        "A video gives DIR/NAME.jsonl (one line per frame: its index, time in seconds and "
        "heads, each with a track id that stays with the head) and DIR/NAME_overlay.mp4 "
        "(docs/inference.md, Video). Heads are detected on the whole frame every N frames, "
        "followed by their predicted mesh in between and confirmed on every frame by the "
        "detector on their region. For speed use --fast, or --no-flip --shift 0 (one network "
        "pass a frame in torch).",
    )
    g.add_argument(
        "--detect-every",
        type=int_at_least(1),
        default=DETECT_EVERY,
        metavar="N",
        help=f"run the face detector on the whole frame every N frames, and whenever a "
        f"head is missed or lost (default {DETECT_EVERY}; 1: every frame)",
    )
    g.add_argument(
        "--max-missed",
        type=int_at_least(0),
        default=MAX_MISSED,
        metavar="K",
        help=f"end a track after K frames in a row on which the detector did not confirm "
        f"it (default {MAX_MISSED}; one that moves a box away from where it was last "
        f"confirmed ends at once); its id is not reused",
    )
    g.add_argument(
        "--smooth",
        choices=("off", "one-euro"),
        default="one-euro",
        help="temporal smoothing of landmarks, mesh, camera and rotation (default one-euro: "
        "the One Euro filter, the rotation on the rotation manifold)",
    )
    g.add_argument(
        "--meshes",
        action="store_true",
        help="also write each head's mesh on each frame: DIR/NAME_meshes/FRAME_TRACK.obj",
    )
    g.add_argument("--no-overlay", action="store_true", help="do not write DIR/NAME_overlay.mp4")
    g.add_argument(
        "--overlay-size",
        type=int_at_least(0),
        default=OVERLAY_SIZE,
        metavar="PX",
        help=f"the overlay video's shorter side at most (default {OVERLAY_SIZE}: a 4K clip's "
        "overlay is 1920 x 1080; 0: the input's size); the JSON Lines stay in the input's "
        "pixels",
    )


def _seed_boxes(args: argparse.Namespace) -> tuple[tuple[float, float, float, float], ...]:
    """``--bbox`` as head boxes for the first frame (face boxes mapped to head boxes)."""
    if not args.bbox:
        return ()
    if args.box_type == "head":
        return tuple(tuple(b) for b in args.bbox)
    from ..data.boxes import face_to_head_box

    return tuple(face_to_head_box(tuple(b)) for b in args.bbox)


def run_videos(
    args: argparse.Namespace,
    predictor: Any,
    videos: Sequence[tuple[Path, str]],
    say: Callable[[str], None],
) -> tuple[list[dict[str, Any]], list[dict[str, str]]]:
    """Predict each ``(video, output name)``; returns what was written and what failed
    (a video that cannot be read is reported by ``say`` and the others go on)."""
    from ..video import DEFAULT_SMOOTHING, TrackerParams, VideoOptions, predict_video

    options = VideoOptions(
        tracker=TrackerParams(detect_every=args.detect_every, max_missed=args.max_missed),
        smoothing=None if args.smooth == "off" else DEFAULT_SMOOTHING,
        overlay=not args.no_overlay,
        overlay_size=args.overlay_size or None,
        meshes=args.meshes,
        progress=not args.no_progress,
        seed_boxes=_seed_boxes(args),
    )
    written: list[dict[str, Any]] = []
    failed: list[dict[str, str]] = []
    for path, name in videos:
        try:
            res = predict_video(predictor, path, args.out, name, options)
        except InputError as exc:
            say(f"dad3d predict: error: {exc}")
            failed.append({"input": str(path), "error": str(exc)})
            continue
        heads = sum(t["frames"] for t in res.tracks)
        written.append(
            {
                "input": str(path),
                "frames": res.frames,
                "tracks": len(res.tracks),
                "heads": heads,
                "frames_per_second": round(res.frames_per_second, 2),
                "files": [str(p) for p in res.files],
            }
        )
        if not res.tracks:
            say(f"{path}: no face found on any of its {res.frames} frames")
    return written, failed
