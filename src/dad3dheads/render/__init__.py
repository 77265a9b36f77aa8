"""A fast CPU rasteriser for triangle meshes, and 2D overlays.

Geometry in the vision camera frame, pixels with a corner origin
(``docs/conventions.md`` §3, §5). :func:`render_mesh` returns the shaded image,
coverage mask, depth and triangle-index buffers; :mod:`.overlay` draws
landmarks, wireframes and pose axes on images.
"""

from __future__ import annotations

from .camera import Camera, OrthographicCamera, PerspectiveCamera
from .overlay import draw_landmarks, draw_pose_axes, draw_wireframe
from .rasterize import (
    DEFAULT_COLOR,
    DEFAULT_LIGHTS,
    Light,
    RenderResult,
    render_mesh,
    vertex_normals,
)

__all__ = [
    "DEFAULT_COLOR",
    "DEFAULT_LIGHTS",
    "Camera",
    "Light",
    "OrthographicCamera",
    "PerspectiveCamera",
    "RenderResult",
    "draw_landmarks",
    "draw_pose_axes",
    "draw_wireframe",
    "render_mesh",
    "vertex_normals",
]
