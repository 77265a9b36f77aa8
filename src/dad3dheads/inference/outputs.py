"""Writing a prediction: ``<stem>.json``, ``<stem>_<k>.obj`` per head, ``<stem>_overlay.png``."""

from __future__ import annotations

import glob
from pathlib import Path

import numpy as np

from ..data.format import atomic_write_bytes
from ..headmodel.export import save_obj
from ..render.overlay import draw_landmarks, draw_pose_axes, draw_wireframe
from .predictor import ImagePrediction

__all__ = ["overlay_image", "write_prediction"]

_BOX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])


def _box_points(xywh: tuple[float, float, float, float]) -> np.ndarray:
    x, y, w, h = xywh
    return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], np.float64)


def overlay_image(image: np.ndarray, result: ImagePrediction, faces: np.ndarray) -> np.ndarray:
    """The image with each head's mesh wireframe, 68 landmarks, face box and pose axes."""
    out = np.asarray(image)[..., :3].copy()
    for h in result.heads:
        out = draw_wireframe(out, h.vertices[:, :2], faces, color=(90, 200, 255), alpha=0.18)
        out = draw_wireframe(out, _box_points(h.bbox), _BOX_EDGES, color=(255, 220, 0), alpha=1.0)
        size = max(h.head_box[2], h.head_box[3])
        out = draw_landmarks(out, h.landmarks_68, color=(0, 255, 0), radius=max(1.5, size / 150))
        out = draw_pose_axes(out, h.rotation_matrix, h.landmarks_68[30], length_px=0.35 * size)
    return out


def write_prediction(
    result: ImagePrediction, image: np.ndarray, out_dir: Path, stem: str, faces: np.ndarray
) -> list[Path]:
    """Write the JSON, one OBJ per head and the overlay PNG; returns the paths written."""
    import orjson
    from PIL import Image

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{stem}.json"]
    atomic_write_bytes(paths[0], orjson.dumps(result.to_json(), option=orjson.OPT_INDENT_2))
    for k, h in enumerate(result.heads):
        p = out_dir / f"{stem}_{k}.obj"
        save_obj(p, h.mesh_vertices, faces)
        paths.append(p)
    # a previous run on the same image with more heads: its extra meshes would
    # contradict the new JSON, so they go (only this stem's numbered OBJ files)
    for old in out_dir.glob(f"{glob.escape(stem)}_*.obj"):
        k = old.stem[len(stem) + 1 :]
        if k.isdigit() and int(k) >= len(result.heads):
            old.unlink()
    p = out_dir / f"{stem}_overlay.png"
    tmp = p.with_name(p.name + ".tmp")
    Image.fromarray(overlay_image(image, result, faces)).save(tmp, format="PNG")
    tmp.replace(p)
    paths.append(p)
    return paths
