"""Contact sheets of a head model: shaded orthographic views drawn with matplotlib.

A small painter's-algorithm renderer (triangles sorted by depth, Lambert +
ambient shading, optional per-vertex colours); enough for documentation
sheets and landmark checks. The fast z-buffer rasteriser for datasets lives
in ``dad3dheads.render``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["draw_mesh", "render_sheet"]


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def draw_mesh(
    ax: Axes,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    yaw: float = 0.0,
    colors: np.ndarray | None = None,
    points: np.ndarray | None = None,
    point_labels: bool = False,
) -> None:
    """Draw a shaded mesh (model space, y up) seen from +z after a yaw rotation."""
    from matplotlib.collections import PolyCollection

    R = _rot_y(yaw)
    v = vertices @ R.T
    tri = v[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    front = n[:, 2] > 0
    light = np.array([0.35, 0.45, 0.82])
    light /= np.linalg.norm(light)
    shade = 0.25 + 0.75 * np.clip(n @ light, 0, 1)
    base = np.array([0.85, 0.72, 0.63]) if colors is None else colors[faces].mean(1)
    rgb = np.clip(np.broadcast_to(base, (len(faces), 3)) * shade[:, None], 0, 1)
    order = np.argsort(tri[:, :, 2].mean(1))
    order = order[front[order]]
    ax.add_collection(
        PolyCollection(
            tri[order][:, :, :2], facecolors=rgb[order], edgecolors=rgb[order], linewidths=0.25
        )
    )
    if points is not None:
        p = points @ R.T
        ax.scatter(p[:, 0], p[:, 1], s=4, c="#d62728", zorder=3)
        if point_labels:
            for i, q in enumerate(p):
                ax.annotate(str(i), (q[0], q[1]), fontsize=4, color="#1f3b99")
    lo, hi = v[:, :2].min(0), v[:, :2].max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2 * 1.05
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_aspect("equal")
    ax.axis("off")


def render_sheet(
    rows: list[tuple[str, list[tuple[str, np.ndarray]]]],
    faces: np.ndarray,
    out: Path,
    *,
    yaw: float = 0.35,
    colors: list[np.ndarray] | None = None,
) -> None:
    """A grid: one row per ``(row title, [(cell title, vertices), ...])``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncol = max(len(cells) for _, cells in rows)
    fig, axes = plt.subplots(len(rows), ncol, figsize=(1.9 * ncol, 2.1 * len(rows)), dpi=110)
    axes = np.atleast_2d(axes)
    k = 0
    for r, (title, cells) in enumerate(rows):
        for c in range(ncol):
            ax = axes[r, c]
            ax.axis("off")
            if c < len(cells):
                name, verts = cells[c]
                col = colors[k] if colors is not None else None
                k += 1
                draw_mesh(ax, verts, faces, yaw=yaw, colors=col)
                ax.set_title(name, fontsize=7)
        axes[r, 0].text(
            -0.08,
            0.5,
            title,
            transform=axes[r, 0].transAxes,
            rotation=90,
            va="center",
            ha="right",
            fontsize=8,
        )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
