"""Mesh export: Wavefront OBJ and PLY (ASCII), written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import atomic_path

__all__ = ["save_mesh", "save_obj", "save_ply"]


def _check(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None) -> None:
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InputError(f"vertices must be (V, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"faces must be (F, 3), got {faces.shape}")
    if faces.size and (faces.min() < 0 or faces.max() >= vertices.shape[0]):
        raise InputError(f"faces index vertices outside 0..{vertices.shape[0] - 1}")
    if colors is not None and colors.shape != vertices.shape:
        raise InputError(f"colors must be (V, 3) like vertices, got {colors.shape}")
    if not np.isfinite(vertices).all():
        raise InputError("vertices contain non-finite values")


def _write_atomic(path: Path, text: str) -> None:
    """``text`` into ``path`` through a temporary file beside it; a failure names ``path``
    (never the temporary file) and leaves no temporary file."""
    try:
        with atomic_path(path) as tmp:
            tmp.write_text(text)
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({exc.strerror or exc})") from None


def _colors01(colors: np.ndarray) -> np.ndarray:
    c = np.asarray(colors, dtype=np.float64)
    return c / 255.0 if c.max() > 1.0 else c


def save_obj(
    path: str | Path, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None
) -> None:
    """Write an OBJ: ``v x y z [r g b]`` (8 decimals; colours in [0, 1]), 1-based faces."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    _check(vertices, faces, colors)
    if colors is None:
        vlines = [f"v {x:.8f} {y:.8f} {z:.8f}" for x, y, z in vertices]
    else:
        c = _colors01(colors)
        vlines = [
            f"v {x:.8f} {y:.8f} {z:.8f} {r:.6f} {g:.6f} {b:.6f}"
            for (x, y, z), (r, g, b) in zip(vertices, c, strict=True)
        ]
    flines = [f"f {a} {b} {c}" for a, b, c in faces + 1]
    _write_atomic(Path(path), "\n".join(["# dad3dheads mesh", *vlines, *flines]) + "\n")


def save_ply(
    path: str | Path, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None
) -> None:
    """Write an ASCII PLY with float vertices (8 decimals), optional uchar colours."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    _check(vertices, faces, colors)
    header = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}"]
    header += ["property double x", "property double y", "property double z"]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    if colors is None:
        vlines = [f"{x:.8f} {y:.8f} {z:.8f}" for x, y, z in vertices]
    else:
        c8 = np.clip(np.round(_colors01(colors) * 255), 0, 255).astype(int)
        vlines = [
            f"{x:.8f} {y:.8f} {z:.8f} {r} {g} {b}"
            for (x, y, z), (r, g, b) in zip(vertices, c8, strict=True)
        ]
    flines = [f"3 {a} {b} {c}" for a, b, c in faces]
    _write_atomic(Path(path), "\n".join([*header, *vlines, *flines]) + "\n")


def save_mesh(
    path: str | Path, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None
) -> None:
    """Write ``.obj`` or ``.ply`` by the file extension."""
    suffix = Path(path).suffix.lower()
    if suffix == ".obj":
        save_obj(path, vertices, faces, colors)
    elif suffix == ".ply":
        save_ply(path, vertices, faces, colors)
    else:
        raise InputError(f"{path}: unsupported mesh format {suffix!r}; use .obj or .ply")
