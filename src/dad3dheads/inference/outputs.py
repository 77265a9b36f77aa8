"""Writing a prediction: ``<stem>.json``, ``<stem>_<k>.obj`` per head, ``<stem>_overlay.png``."""

from __future__ import annotations

import glob
from pathlib import Path

import numpy as np

from ..headmodel.export import save_obj
from ..io import staged_files
from ..render.overlay import draw_landmarks, draw_pose_axes, draw_wireframe
from .predictor import ImagePrediction

__all__ = ["draw_head", "overlay_image", "write_prediction"]

_BOX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])


def _box_points(xywh: tuple[float, float, float, float]) -> np.ndarray:
    x, y, w, h = xywh
    return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], np.float64)


def _window(points: np.ndarray, margin: float, width: int, height: int) -> tuple[int, ...]:
    """The pixel window ``(x0, y0, x1, y1)`` holding every finite point with ``margin``,
    within the image."""
    p = points[np.isfinite(points).all(axis=1)]
    if len(p) == 0:
        return (0, 0, 0, 0)
    lo = np.floor(p.min(axis=0) - margin)
    hi = np.ceil(p.max(axis=0) + margin)
    x0, y0 = (int(np.clip(v, 0, n)) for v, n in zip(lo, (width, height), strict=True))
    x1, y1 = (int(np.clip(v, 0, n)) for v, n in zip(hi, (width, height), strict=True))
    return (x0, y0, x1, y1)


def draw_head(
    out: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    box: tuple[float, float, float, float],
    landmarks: np.ndarray,
    rotation: np.ndarray,
    head_box: tuple[float, float, float, float],
) -> None:
    """Draw one head in place on ``out``: its mesh wireframe (``vertices`` ``(V, 2+)``
    pixels), face ``box``, 68 ``landmarks`` and pose axes from the nose tip, sized by
    ``head_box``. Drawn on the window of the image the drawing covers (plus a
    margin), so the working memory follows the head's size, not the photo's."""
    H, W = out.shape[:2]
    # sized by the head, but never beyond the picture's own size: a box far outside it
    # (or a fit gone astray) must not allocate discs and axes of millions of pixels
    size = min(max(head_box[2], head_box[3]), 2.0 * max(W, H))
    radius = max(1.5, min(size / 150, max(W, H) / 50))
    length = 0.35 * size
    nose = np.asarray(landmarks[30], np.float64)
    corners = _box_points(box)
    reach = np.stack([nose - length, nose + length])
    points = np.concatenate([vertices[:, :2], corners, landmarks[:, :2], reach])
    x0, y0, x1, y1 = _window(points, radius + 4.0, W, H)
    if x0 >= x1 or y0 >= y1:
        return  # nothing of this head falls in the picture
    off = np.array([x0, y0], np.float64)
    win = out[y0:y1, x0:x1]
    win = draw_wireframe(win, vertices[:, :2] - off, faces, color=(90, 200, 255), alpha=0.18)
    win = draw_wireframe(win, corners - off, _BOX_EDGES, color=(255, 220, 0), alpha=1.0)
    win = draw_landmarks(win, landmarks[:, :2] - off, color=(0, 255, 0), radius=radius)
    win = draw_pose_axes(win, rotation, nose - off, length_px=length)
    out[y0:y1, x0:x1] = win


def overlay_image(image: np.ndarray, result: ImagePrediction, faces: np.ndarray) -> np.ndarray:
    """The image with each head's mesh wireframe, 68 landmarks, face box and pose axes
    (:func:`draw_head`): a 144 MP photo costs its own copy and little more."""
    out = np.asarray(image)[..., :3].copy()
    for h in result.heads:
        draw_head(out, h.vertices, faces, h.bbox, h.landmarks_68, h.rotation_matrix, h.head_box)
    return out


def write_prediction(
    result: ImagePrediction, image: np.ndarray, out_dir: Path, stem: str, faces: np.ndarray
) -> list[Path]:
    """Write the JSON, one OBJ per head and the overlay PNG; returns the paths written.

    All or nothing: every file is made first (the overlay drawn and encoded, the meshes
    written) in a private folder inside ``out_dir``, then moved into place together, so
    a failure (or an interrupt) before the move leaves an earlier run's files as they
    were, never one image's files from two runs."""
    import io

    import orjson
    from PIL import Image

    png = io.BytesIO()
    Image.fromarray(overlay_image(image, result, faces)).save(png, format="PNG")
    names = [f"{stem}.json", *(f"{stem}_{k}.obj" for k in range(len(result.heads)))]
    names.append(f"{stem}_overlay.png")
    with staged_files(out_dir) as staging:
        (staging / names[0]).write_bytes(orjson.dumps(result.to_json(), option=orjson.OPT_INDENT_2))
        for k, h in enumerate(result.heads):
            save_obj(staging / names[1 + k], h.mesh_vertices, faces)
        (staging / names[-1]).write_bytes(png.getvalue())
    # a previous run on the same image with more heads: its extra meshes would
    # contradict the new JSON, so they go (only this stem's numbered OBJ files)
    for old in out_dir.glob(f"{glob.escape(stem)}_*.obj"):
        number = old.stem[len(stem) + 1 :]
        if number.isdigit() and int(number) >= len(result.heads):
            old.unlink()
    return [out_dir / n for n in names]
