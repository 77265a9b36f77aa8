"""The overlay video's frames: each head drawn as ``predict`` draws it on a photo, fast.

A frame gets what :func:`~dad3dheads.inference.outputs.draw_head` draws on a
photo (the mesh wireframe, the face box, the 68 landmarks and the pose axes,
each head on its own window of the picture) plus the head's track id. Drawing
a photo's wireframe starts by finding the mesh's unique edges among its
triangles and sampling them in numpy: on a video that would take most of the
frame's time, so :class:`FrameDrawer` finds them once and rasterises them with a
numba kernel (``video/_kernels.py``: the same samples every half pixel along
each edge, each pixel blended once); the box, landmarks and axes are
:mod:`dad3dheads.render.overlay`'s own.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from ..render.overlay import draw_landmarks, draw_pose_axes, draw_wireframe

if TYPE_CHECKING:
    from ..inference.predictor import HeadPrediction

__all__ = ["FrameDrawer", "overlay_scale", "unique_edges"]

_BOX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
#: the colours and opacity of ``inference/outputs.py``'s drawing
_MESH_COLOR = np.array([90.0, 200.0, 255.0])
_MESH_ALPHA = 0.18
_BOX_COLOR = (255, 220, 0)
_LANDMARK_COLOR = (0, 255, 0)


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """The ``(E, 2)`` distinct edges of ``(F, 3)`` triangles, lower index first."""
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    n = int(e.max()) + 1 if len(e) else 1
    keys = np.unique(e[:, 0] * n + e[:, 1])
    return np.stack([keys // n, keys % n], axis=1)


def _blend_edges(
    win: np.ndarray, points: np.ndarray, edges: np.ndarray, color: np.ndarray, alpha: float
) -> None:
    """Blend 1-pixel lines between ``points`` (``(N, 2)`` window pixels) along ``edges`` into
    ``win`` (uint8, in place); each pixel is blended once, as ``draw_wireframe`` does."""
    from ._kernels import blend_marked, mark_edges

    hit = np.zeros(win.shape[:2], dtype=bool)
    mark_edges(np.ascontiguousarray(points, np.float64), edges, hit)
    blend_marked(win, hit, np.asarray(color, np.float64), float(alpha))


class FrameDrawer:
    """Draws tracked heads on video frames (module docstring); ``faces`` the mesh's
    triangles (``Predictor.faces``)."""

    def __init__(self, faces: np.ndarray) -> None:
        self.edges = np.ascontiguousarray(unique_edges(faces), np.int64)

    def draw(
        self, image: np.ndarray, heads: list[tuple[int, HeadPrediction]], scale: float = 1.0
    ) -> np.ndarray:
        """A copy of the ``(H, W, 3)`` uint8 frame with each ``(track id, head)`` drawn; with
        ``scale`` < 1 the frame is first reduced (area-averaged) to ``round(W * scale)`` x
        ``round(H * scale)`` and the heads drawn at that size."""
        if scale < 1.0:
            out, heads = _reduced(image, heads, scale)
        else:
            out = np.array(image[..., :3], dtype=np.uint8, copy=True)
        for _, h in heads:
            self._head(out, h)
        if heads:
            _label(out, heads)
        return out

    def _head(self, out: np.ndarray, h: HeadPrediction) -> None:
        """One head on the window of ``out`` its drawing covers (``draw_head``'s layout)."""
        H, W = out.shape[:2]
        size = max(h.head_box[2], h.head_box[3])
        radius = max(1.5, size / 150)
        length = 0.35 * size
        landmarks = np.asarray(h.landmarks_68, np.float64)
        nose = landmarks[30]
        x, y, w, hh = h.bbox
        corners = np.array([[x, y], [x + w, y], [x + w, y + hh], [x, y + hh]], np.float64)
        verts = np.asarray(h.vertices, np.float64)[:, :2]
        pts = np.concatenate([verts, corners, landmarks, [nose - length, nose + length]])
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) == 0:
            return
        margin = radius + 4.0
        x0, y0 = np.clip(np.floor(pts.min(0) - margin), 0, [W, H]).astype(int)
        x1, y1 = np.clip(np.ceil(pts.max(0) + margin), 0, [W, H]).astype(int)
        if x0 >= x1 or y0 >= y1:
            return
        off = np.array([x0, y0], np.float64)
        win = out[y0:y1, x0:x1]
        _blend_edges(win, verts - off, self.edges, _MESH_COLOR, _MESH_ALPHA)
        win = draw_wireframe(win, corners - off, _BOX_EDGES, color=_BOX_COLOR, alpha=1.0)
        win = draw_landmarks(win, landmarks - off, color=_LANDMARK_COLOR, radius=radius)
        win = draw_pose_axes(win, h.rotation_matrix, nose - off, length_px=length)
        out[y0:y1, x0:x1] = win


def overlay_scale(size: tuple[int, int], shorter_side: int | None) -> float:
    """The factor that brings a ``(W, H)`` frame's shorter side to at most ``shorter_side``
    pixels (1.0: no reduction, or ``None``)."""
    if not shorter_side or min(size) <= shorter_side:
        return 1.0
    return shorter_side / min(size)


def _reduced(
    image: np.ndarray, heads: list[tuple[int, HeadPrediction]], scale: float
) -> tuple[np.ndarray, list[tuple[int, HeadPrediction]]]:
    """The frame reduced by ``scale`` and its heads' drawn coordinates scaled to it."""
    from dataclasses import replace

    from PIL import Image

    H, W = image.shape[:2]
    size = (max(2, round(W * scale)), max(2, round(H * scale)))
    pil = Image.fromarray(np.ascontiguousarray(image[..., :3]))
    k = int(1.0 / scale + 1e-9)  # PIL's whole-factor box reduction is 6x its resize
    if k >= 2:
        pil = pil.reduce(k)
    if pil.size != size:
        pil = pil.resize(size, Image.Resampling.BOX)
    small = np.array(pil)
    sx, sy = size[0] / W, size[1] / H

    def box(b: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        return (b[0] * sx, b[1] * sy, b[2] * sx, b[3] * sy)

    scaled = []
    for track_id, h in heads:
        v = np.array(h.vertices, np.float64, copy=True)
        v[:, 0] *= sx
        v[:, 1] *= sy
        lm = np.asarray(h.landmarks_68, np.float64) * np.array([sx, sy])
        scaled.append(
            (track_id, replace(h, bbox=box(h.bbox), head_box=box(h.head_box), vertices=v,
                               landmarks_68=lm))
        )  # fmt: skip
    return small, scaled


def _label(out: np.ndarray, heads: list[tuple[int, HeadPrediction]]) -> None:
    """Each head's track id written above its face box (in place), on a small window about
    the text only (converting a whole 1080p frame to PIL and back cost more than the
    drawing)."""
    from PIL import Image, ImageDraw

    H, W = out.shape[:2]
    for track_id, h in heads:
        x, y = max(0.0, h.bbox[0]), max(0.0, h.bbox[1] - 12)
        x0, y0 = int(min(x, W - 1)), int(min(y, H - 1))
        x1, y1 = min(W, x0 + 64), min(H, y0 + 16)
        if x1 <= x0 or y1 <= y0:
            continue
        pil = Image.fromarray(np.ascontiguousarray(out[y0:y1, x0:x1]))
        draw = ImageDraw.Draw(pil)
        draw.text((x - x0, y - y0), f"#{track_id}", fill=_BOX_COLOR, font=_font())
        out[y0:y1, x0:x1] = np.asarray(pil)


@lru_cache(maxsize=1)
def _font() -> Any:
    """PIL's built-in font, loaded once (it is decoded from the package each time)."""
    from PIL import ImageFont

    return ImageFont.load_default()
