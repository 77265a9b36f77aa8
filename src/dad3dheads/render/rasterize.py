"""Triangle-mesh rendering on the CPU: depth-tested, shaded, optionally supersampled.

Geometry is in the vision camera frame (``docs/conventions.md`` §3: x right,
y down, z forward) and pixels follow §5 (corner origin, pixel ``(i, j)``
centred at ``(i + 0.5, j + 0.5)``). A pixel is covered when its centre lies
inside the projected triangle; centres exactly on an edge follow the top-left
rule, so meshes are drawn without gaps or double coverage along shared edges.

Per-vertex work (projection, normals) is vectorised in numpy; the scan
conversion and the shading are numba loops (:mod:`._kernels`), compiled on the
first call and cached on disk afterwards.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from . import _kernels
from .camera import OrthographicCamera, PerspectiveCamera

__all__ = [
    "DEFAULT_COLOR",
    "DEFAULT_LIGHTS",
    "Light",
    "RenderResult",
    "render_mesh",
    "vertex_normals",
]

#: albedo of meshes rendered without vertex colours or texture
DEFAULT_COLOR = (0.7, 0.7, 0.7)


@dataclass(frozen=True)
class Light:
    """A directional light.

    Attributes:
        direction: ``(3,)`` vector FROM the surface TOWARD the light, in the
            camera frame (x right, y down, z forward: ``(0, 0, -1)`` shines
            along the optical axis, from behind the camera). Normalised when
            rendering; must be non-zero.
        color: RGB of the light, usually in [0, 1].
        intensity: multiplier of ``color``.
    """

    direction: tuple[float, float, float]
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 1.0

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=np.float64)
        c = np.asarray(self.color, dtype=np.float64)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.any(d != 0):
            raise InputError(f"light direction must be a finite non-zero 3-vector, got {d}")
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InputError(f"light color must be a finite RGB triple, got {c}")
        if not np.isfinite(self.intensity):
            raise InputError(f"light intensity must be finite, got {self.intensity}")
        object.__setattr__(self, "direction", tuple(float(x) for x in d))
        object.__setattr__(self, "color", tuple(float(x) for x in c))
        object.__setattr__(self, "intensity", float(self.intensity))


#: a key light from the upper left and a weaker fill light from the right, both
#: in front of the subject (on the camera side)
DEFAULT_LIGHTS: tuple[Light, ...] = (
    Light((-0.4, -0.5, -1.0), intensity=0.55),
    Light((0.7, -0.1, -0.8), intensity=0.25),
)


@dataclass
class RenderResult:
    """What :func:`render_mesh` returns.

    Attributes:
        image: ``(H, W, 3)`` float32 in [0, 1], composited over the background.
        mask: ``(H, W)`` float32 coverage in [0, 1]: 0 or 1 without
            anti-aliasing, the covered fraction of the ``k x k`` samples with
            ``antialias=k``.
        depth: ``(H, W)`` float32 camera depth ``z`` of the nearest surface,
            inf where empty (with anti-aliasing: the nearest of the samples).
        face_index: ``(H, W)`` int32 index of the nearest triangle, -1 where
            empty (with anti-aliasing: the triangle of the nearest sample).
    """

    image: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    face_index: np.ndarray


def _as_vertices(vertices: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"vertices must have shape (V, 3), got {v.shape}")
    if not np.issubdtype(v.dtype, np.number) or np.issubdtype(v.dtype, np.complexfloating):
        raise InputError(f"vertices must be real numbers, got dtype {v.dtype}")
    return np.ascontiguousarray(v, dtype=np.float64)


def _as_index(
    index: np.ndarray, name: str, n_rows: int | None, n_items: int, item: str
) -> np.ndarray:
    a = np.asarray(index)
    if a.ndim != 2 or a.shape[1] != 3 or (n_rows is not None and a.shape[0] != n_rows):
        rows = "F" if n_rows is None else str(n_rows)
        raise InputError(f"{name} must have shape ({rows}, 3), got {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise InputError(f"{name} must hold integers, got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=np.int64)
    if a.size and (a.min() < 0 or a.max() >= n_items):
        raise InputError(
            f"{name} index {item}s out of range: found [{a.min()}, {a.max()}] for {n_items} {item}s"
        )
    return a


def _as_colors(image: np.ndarray, name: str, shape: tuple[int, ...] | None) -> np.ndarray:
    """A float image / colour array in [0, 1]: uint8 is divided by 255."""
    a = np.asarray(image)
    if shape is not None and a.shape != shape:
        want = "(" + ", ".join(str(s) for s in shape) + ")"
        raise InputError(f"{name} must have shape {want}, got {a.shape}")
    if a.dtype == np.uint8:
        return a.astype(np.float32) / np.float32(255.0)
    if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
        raise InputError(f"{name} must be real numbers or uint8, got dtype {a.dtype}")
    return a


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Smooth, area-weighted unit vertex normals.

    Each vertex gets the sum of ``(v1 - v0) x (v2 - v0)`` over its triangles
    (twice their area times their unit normal), normalised. For counter-
    clockwise triangles seen from outside in a right-handed frame (FLAME, and
    the vision frame, which is a rotation of it) the normals point outward.

    Args:
        vertices: ``(V, 3)`` float.
        faces: ``(F, 3)`` int, valid vertex indices.

    Returns:
        ``(V, 3)`` float64; zero rows for vertices on no (non-degenerate) triangle.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    V = len(v)
    if len(f) == 0:
        return np.zeros((V, 3))
    v0 = v[f[:, 0]]
    fn = np.cross(v[f[:, 1]] - v0, v[f[:, 2]] - v0)
    flat = f.ravel()
    n = np.empty((V, 3))
    for k in range(3):
        n[:, k] = np.bincount(flat, weights=np.repeat(fn[:, k], 3), minlength=V)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(length > 0, n / length, 0.0)
    n[~np.isfinite(n).all(axis=1)] = 0.0
    return n


def _background(
    background: np.ndarray | tuple[float, float, float] | None, H: int, W: int
) -> np.ndarray | None:
    """``(H, W, 3)`` or ``(3,)`` float32 in [0, 1], or None for black."""
    if background is None:
        return None
    b = np.asarray(background)
    if b.shape == (3,):
        b = _as_colors(b, "background", (3,))
    elif b.ndim == 3:
        b = _as_colors(b, "background", (H, W, 3))
    else:
        raise InputError(
            f"background must be None, an RGB triple or an ({H}, {W}, 3) image, got shape {b.shape}"
        )
    b = np.asarray(b, dtype=np.float32)
    if b.size and not (np.all(np.isfinite(b)) and b.min() >= 0.0 and b.max() <= 1.0):
        raise InputError(
            "background values must lie in [0, 1] (floats) or be a uint8 array, "
            f"got range [{b.min()}, {b.max()}]"
        )
    return b


def _lights(lights: Sequence[Light]) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(lights, Light):
        lights = (lights,)
    dirs = np.zeros((len(lights), 3))
    cols = np.zeros((len(lights), 3))
    for k, light in enumerate(lights):
        if not isinstance(light, Light):
            raise InputError(f"lights must be Light instances, got {type(light).__name__}")
        d = np.asarray(light.direction, dtype=np.float64)
        dirs[k] = d / np.linalg.norm(d)
        cols[k] = np.asarray(light.color, dtype=np.float64) * light.intensity
    return dirs, cols


def _check_parameters(
    camera: PerspectiveCamera | OrthographicCamera,
    antialias: int,
    ambient: float,
    specular: float,
    shininess: float,
) -> None:
    """Type and range checks of :func:`render_mesh`'s camera and scalar arguments."""
    if not isinstance(camera, PerspectiveCamera | OrthographicCamera):
        raise InputError(
            f"camera must be a PerspectiveCamera or OrthographicCamera, got {type(camera).__name__}"
        )
    if isinstance(antialias, bool) or not isinstance(antialias, int | np.integer) or antialias < 1:
        raise InputError(f"antialias must be an integer >= 1, got {antialias!r}")
    for name, value in (("ambient", ambient), ("specular", specular), ("shininess", shininess)):
        if not np.isfinite(value):
            raise InputError(f"{name} must be finite, got {value!r}")


@dataclass(frozen=True)
class _Albedo:
    """The colour source, as :func:`._kernels.shade` takes it.

    ``mode`` 0: ``const`` (``(3,)`` float64); 1: ``vertex_colors`` (``(V, 3)``
    float64); 2: ``texture`` (``(Ht, Wt, 3)`` float32) at ``uv`` (``(T, 2)``
    float64) indexed by ``faces_uv`` (``(F, 3)`` int64). Unused arrays are
    small placeholders of the right dtype.
    """

    mode: int
    const: np.ndarray
    vertex_colors: np.ndarray
    uv: np.ndarray
    faces_uv: np.ndarray
    texture: np.ndarray


def _albedo(
    f: np.ndarray,
    V: int,
    vertex_colors: np.ndarray | None,
    uv: np.ndarray | None,
    faces_uv: np.ndarray | None,
    texture: np.ndarray | None,
) -> _Albedo:
    """Validate the colour arguments of :func:`render_mesh` for faces ``f`` on ``V`` vertices."""
    const_color = np.asarray(DEFAULT_COLOR, dtype=np.float64)
    vcol = np.zeros((1, 3))
    uv_a = np.zeros((1, 2))
    fuv = np.zeros((1, 3), dtype=np.int64)
    tex = np.zeros((1, 1, 3), dtype=np.float32)
    color_mode = 0
    if texture is not None:
        if vertex_colors is not None:
            raise InputError("give either vertex_colors or texture, not both")
        if uv is None:
            raise InputError("texture needs uv (T, 2) texture coordinates")
        t = _as_colors(texture, "texture", None)
        if t.ndim != 3 or t.shape[2] != 3 or t.shape[0] == 0 or t.shape[1] == 0:
            raise InputError(f"texture must have shape (Ht, Wt, 3), got {t.shape}")
        tex = np.ascontiguousarray(t, dtype=np.float32)
        uv_a = np.asarray(uv)
        if uv_a.ndim != 2 or uv_a.shape[1] != 2:
            raise InputError(f"uv must have shape (T, 2), got {uv_a.shape}")
        uv_a = np.ascontiguousarray(uv_a, dtype=np.float64)
        if faces_uv is None:
            if len(uv_a) != V:
                raise InputError(
                    f"faces_uv is required when uv has {len(uv_a)} rows but there are {V} vertices"
                )
            fuv = f
        else:
            fuv = _as_index(faces_uv, "faces_uv", len(f), len(uv_a), "uv")
        color_mode = 2
    elif uv is not None or faces_uv is not None:
        raise InputError("uv / faces_uv given without a texture")
    elif vertex_colors is not None:
        c = _as_colors(vertex_colors, "vertex_colors", (V, 3))
        vcol = np.ascontiguousarray(c, dtype=np.float64)
        color_mode = 1
    return _Albedo(color_mode, const_color, vcol, uv_a, fuv, tex)


@dataclass(frozen=True)
class _Projection:
    """Vertices projected for the kernels (see :func:`._kernels.rasterize`).

    ``proj``: ``(V, 3)`` pixel x, y and depth; ``pw``: ``(V,)`` interpolation
    weights (``1 / z`` perspective, 1 orthographic); ``valid``: ``(V,)`` bool;
    ``zmin, zmax``: depth range kept; ``front_sign``: sign of the pixel-space
    area of a front-facing triangle; ``perspective`` and the intrinsics
    ``fx, fy, cx, cy`` rebuild the view rays in :func:`._kernels.shade`.
    """

    proj: np.ndarray
    pw: np.ndarray
    valid: np.ndarray
    zmin: float
    zmax: float
    front_sign: float
    perspective: bool
    fx: float
    fy: float
    cx: float
    cy: float


def _project(cam: PerspectiveCamera | OrthographicCamera, v: np.ndarray) -> _Projection:
    proj = cam.project(v)
    if isinstance(cam, PerspectiveCamera):
        z = proj[:, 2]
        valid = np.isfinite(proj).all(axis=1) & (z >= cam.near)
        with np.errstate(divide="ignore"):
            pw = 1.0 / z
        return _Projection(
            proj,
            pw,
            valid,
            float(cam.near),
            float(cam.far),
            -1.0 if cam.fx * cam.fy > 0 else 1.0,
            True,
            float(cam.fx),
            float(cam.fy),
            float(cam.cx),
            float(cam.cy),
        )
    valid = np.isfinite(proj).all(axis=1)
    pw = np.ones(len(v))
    return _Projection(proj, pw, valid, -np.inf, np.inf, -1.0, False, 1.0, 1.0, 0.0, 0.0)


def _rasterize(
    p: _Projection, f: np.ndarray, cull_backfaces: bool, Hk: int, Wk: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth (float64, inf where empty), face index (int32, -1) and weight buffers."""
    depth = np.full((Hk, Wk), np.inf)
    face_index = np.full((Hk, Wk), -1, dtype=np.int32)
    weights = np.zeros((Hk, Wk, 3), dtype=np.float32)
    if len(f):
        _kernels.rasterize(
            np.ascontiguousarray(p.proj[:, 0]),
            np.ascontiguousarray(p.proj[:, 1]),
            np.ascontiguousarray(p.proj[:, 2]),
            p.pw,
            p.valid,
            f,
            bool(cull_backfaces),
            p.front_sign,
            p.zmin,
            p.zmax,
            depth,
            face_index,
            weights,
        )
    return depth, face_index, weights


def _shade(
    p: _Projection,
    f: np.ndarray,
    normals: np.ndarray,
    albedo: _Albedo,
    light_dirs: np.ndarray,
    light_cols: np.ndarray,
    ambient: float,
    specular: float,
    shininess: float,
    depth: np.ndarray,
    face_index: np.ndarray,
    weights: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Premultiplied image and coverage mask of the buffers of :func:`_rasterize`."""
    Hk, Wk = depth.shape
    image = np.zeros((Hk, Wk, 3), dtype=np.float32)
    mask = np.zeros((Hk, Wk), dtype=np.float32)
    if len(f):
        _kernels.shade(
            face_index,
            weights,
            depth,
            f,
            normals,
            albedo.mode,
            albedo.const,
            albedo.vertex_colors,
            albedo.uv,
            albedo.faces_uv,
            albedo.texture,
            p.perspective,
            p.fx,
            p.fy,
            p.cx,
            p.cy,
            light_dirs,
            light_cols,
            float(ambient),
            float(specular),
            float(shininess),
            image,
            mask,
        )
    return image, mask


def _resolve(
    k: int,
    H: int,
    W: int,
    image: np.ndarray,
    mask: np.ndarray,
    depth: np.ndarray,
    face_index: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The ``k x k`` supersampled buffers reduced to ``(H, W)`` (:func:`._kernels.resolve`)."""
    out_image = np.empty((H, W, 3), dtype=np.float32)
    out_mask = np.empty((H, W), dtype=np.float32)
    out_depth = np.empty((H, W), dtype=np.float32)
    out_face = np.empty((H, W), dtype=np.int32)
    _kernels.resolve(k, image, mask, depth, face_index, out_image, out_mask, out_depth, out_face)
    return out_image, out_mask, out_depth, out_face


def render_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    camera: PerspectiveCamera | OrthographicCamera,
    *,
    vertex_colors: np.ndarray | None = None,
    uv: np.ndarray | None = None,
    faces_uv: np.ndarray | None = None,
    texture: np.ndarray | None = None,
    lights: Sequence[Light] = DEFAULT_LIGHTS,
    ambient: float = 0.35,
    specular: float = 0.15,
    shininess: float = 20.0,
    background: np.ndarray | tuple[float, float, float] | None = None,
    antialias: int = 1,
    cull_backfaces: bool = False,
) -> RenderResult:
    """Render a triangle mesh with a depth buffer, smooth shading and optional supersampling.

    Depth and every attribute (normal, colour, uv) are interpolated
    perspective-correctly (linearly for an orthographic camera). Triangles with
    a vertex nearer than ``camera.near`` (or a non-finite vertex) are skipped
    whole, not clipped; surfaces beyond ``camera.far`` are dropped per pixel.

    Shading, per light ``l`` (unit direction toward the light, colour times
    intensity ``c_l``)::

        colour = albedo * ambient
               + sum_l c_l * (albedo * max(0, n.l) + specular * max(0, n.h)^shininess)

    with the specular term only where ``n.l > 0``, ``n`` the interpolated
    area-weighted vertex normal (flipped toward the camera where it faces away:
    two-sided lighting), ``v`` the unit vector toward the camera centre and
    ``h = normalise(l + v)``; the result is clipped to [0, 1].

    Args:
        vertices: ``(V, 3)`` float, camera frame (x right, y down, z forward).
        faces: ``(F, 3)`` int, counter-clockwise seen from outside in a y-up
            frame (FLAME convention). A triangle facing the camera then has a
            NEGATIVE signed area ``(x1-x0)(y2-y0) - (y1-y0)(x2-x0)`` in the
            y-down pixel coordinates (it still looks counter-clockwise on
            screen); this is what ``cull_backfaces`` tests (sign flipped when
            ``fx * fy < 0``).
        camera: :class:`PerspectiveCamera` or :class:`OrthographicCamera`; sets
            the image size.
        vertex_colors: ``(V, 3)`` RGB in [0, 1] (float) or uint8.
        uv: ``(T, 2)`` texture coordinates in [0, 1], ``v`` pointing UP: texture
            row ``(1 - v) * Ht``, column ``u * Wt`` (corner origin); outside
            [0, 1] the edge texels repeat.
        faces_uv: ``(F, 3)`` int indices into ``uv``; may be omitted when
            ``T == V`` (then ``faces`` indexes ``uv``).
        texture: ``(Ht, Wt, 3)`` float in [0, 1] or uint8, sampled bilinearly.
            Needs ``uv``; excludes ``vertex_colors``. Without either the
            albedo is :data:`DEFAULT_COLOR` (grey 0.7).
        lights: directional :class:`Light` s (default :data:`DEFAULT_LIGHTS`);
            ``()`` for ambient only.
        ambient: ambient factor on the albedo.
        specular: Blinn-Phong specular strength (white, times the light colour).
        shininess: Blinn-Phong exponent.
        background: None (black), an RGB triple, or an ``(H, W, 3)`` image, as
            floats in [0, 1] or uint8.
        antialias: ``k >= 1``: render ``k x k`` samples per pixel (the camera
            scaled by ``k``) and box-filter image and mask; the mask becomes
            the covered fraction and the image is the coverage-weighted blend
            of the surface and the background. ``depth`` and ``face_index``
            come from the NEAREST of a pixel's samples.
        cull_backfaces: drop triangles facing away from the camera (by their
            winding, as described for ``faces``).

    Returns:
        :class:`RenderResult` with ``(H, W)`` buffers, ``H, W = camera.height,
        camera.width``.

    Raises:
        ValueError: on wrong shapes, dtypes, out-of-range indices or
            parameters, with a message naming the argument.
    """
    _check_parameters(camera, antialias, ambient, specular, shininess)
    v = _as_vertices(vertices)
    f = _as_index(faces, "faces", None, len(v), "vertex")
    H, W = camera.height, camera.width
    albedo = _albedo(f, len(v), vertex_colors, uv, faces_uv, texture)
    bg = _background(background, H, W)
    light_dirs, light_cols = _lights(lights)

    k = int(antialias)
    cam = camera.scaled(k) if k > 1 else camera
    p = _project(cam, v)
    normals = vertex_normals(v, f)
    depth, face_index, weights = _rasterize(p, f, cull_backfaces, cam.height, cam.width)
    image, mask = _shade(
        p,
        f,
        normals,
        albedo,
        light_dirs,
        light_cols,
        ambient,
        specular,
        shininess,
        depth,
        face_index,
        weights,
    )
    if k > 1:
        image, mask, depth, face_index = _resolve(k, H, W, image, mask, depth, face_index)
    if bg is not None:
        image += bg * (1.0 - mask)[..., None]
        np.clip(image, 0.0, 1.0, out=image)
    return RenderResult(
        image=image,
        mask=mask,
        depth=depth.astype(np.float32, copy=False),
        face_index=face_index,
    )
