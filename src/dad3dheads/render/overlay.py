"""2D overlays: landmarks, wireframes and head-pose axes, drawn with numpy.

Every function takes an ``(H, W, 3)`` uint8 or float image and returns a NEW
image of the same shape and dtype; the input is never modified. Colours are
RGB triples in the image's own range: 0-255 for uint8 images, 0-1 for float
images. Points are in the corner-origin pixel convention of
``docs/conventions.md`` §5: ``(i + 0.5, j + 0.5)`` is the centre of pixel
column ``i``, row ``j``; points may lie outside the image (what falls outside
is clipped).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["draw_landmarks", "draw_pose_axes", "draw_wireframe"]

_GREEN = (0.0, 1.0, 0.0)
_CYAN = (0.0, 0.8, 1.0)
_AXIS_COLORS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _check_image(image: np.ndarray) -> tuple[np.ndarray, float]:
    """Validate ``image``; return a float64 working copy and its value scale."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"image must have shape (H, W, 3), got {img.shape}")
    if img.dtype == np.uint8:
        return img.astype(np.float64), 255.0
    if not np.issubdtype(img.dtype, np.floating):
        raise InputError(f"image must be uint8 or float, got dtype {img.dtype}")
    return img.astype(np.float64), 1.0


def _finish(work: np.ndarray, image: np.ndarray) -> np.ndarray:
    dtype = np.asarray(image).dtype
    if dtype == np.uint8:
        return np.clip(np.rint(work), 0, 255).astype(np.uint8)
    return work.astype(dtype)


def _color(
    color: tuple[float, float, float] | np.ndarray | None,
    scale: float,
    default: tuple[float, ...],
    n: int | None = None,
) -> np.ndarray:
    """``(3,)`` (or ``(n, 3)`` when allowed) float64 colour in the image's range."""
    if color is None:
        return np.asarray(default, dtype=np.float64) * scale
    c = np.asarray(color, dtype=np.float64)
    if c.shape == (3,) or (n is not None and c.shape == (n, 3)):
        if not np.all(np.isfinite(c)):
            raise InputError("color must be finite")
        return c
    want = "(3,)" if n is None else f"(3,) or ({n}, 3)"
    raise InputError(f"color must have shape {want}, got {c.shape}")


def _check_points(points_xy: np.ndarray) -> np.ndarray:
    p = np.asarray(points_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise InputError(f"points_xy must have shape (N, 2) (or (N, 3), z ignored), got {p.shape}")
    return p[:, :2]


def draw_landmarks(
    image: np.ndarray,
    points_xy: np.ndarray,
    color: tuple[float, float, float] | np.ndarray | None = None,
    radius: float = 2.0,
) -> np.ndarray:
    """Draw filled discs at 2D points.

    A pixel is painted when its centre lies within ``radius`` of a point; the
    pixel containing the point is always painted (so small radii still show).

    Args:
        image: ``(H, W, 3)`` uint8 or float.
        points_xy: ``(N, 2)`` pixel coordinates (corner origin), or ``(N, 3)``
            with a third column that is ignored (e.g. ``camera.project``).
            Non-finite points are skipped.
        color: ``(3,)`` or per-point ``(N, 3)`` RGB in the image's range;
            default green.
        radius: disc radius in pixels (``>= 0``).

    Returns:
        A new ``(H, W, 3)`` image of the input's dtype.
    """
    work, scale = _check_image(image)
    p = _check_points(points_xy)
    col = _color(color, scale, _GREEN, n=len(p))
    if not (np.isfinite(radius) and radius >= 0):
        raise InputError(f"radius must be finite and >= 0, got {radius!r}")
    H, W = work.shape[:2]
    r = int(np.ceil(radius)) + 1
    ok = np.isfinite(p).all(axis=1)
    ok &= (p[:, 0] > -r - 1) & (p[:, 0] < W + r + 1) & (p[:, 1] > -r - 1) & (p[:, 1] < H + r + 1)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return _finish(work, image)
    q = p[idx]
    offs = np.arange(-r, r + 1)
    ox, oy = (a.ravel() for a in np.meshgrid(offs, offs))
    ii = np.floor(q[:, :1]).astype(np.int64) + ox[None]
    jj = np.floor(q[:, 1:]).astype(np.int64) + oy[None]
    d2 = (ii + 0.5 - q[:, :1]) ** 2 + (jj + 0.5 - q[:, 1:]) ** 2
    sel = (d2 <= radius * radius) | ((ox == 0) & (oy == 0))[None]
    sel &= (ii >= 0) & (ii < W) & (jj >= 0) & (jj < H)
    owner = np.broadcast_to(idx[:, None], sel.shape)[sel]
    work[jj[sel], ii[sel]] = col[owner] if col.ndim == 2 else col
    return _finish(work, image)


def _edges(edges_or_faces: np.ndarray, n_points: int) -> np.ndarray:
    e = np.asarray(edges_or_faces)
    if e.ndim != 2 or e.shape[1] not in (2, 3):
        raise InputError(f"edges_or_faces must have shape (E, 2) or (F, 3), got {e.shape}")
    if e.size and not np.issubdtype(e.dtype, np.integer):
        raise InputError(f"edges_or_faces must hold integers, got dtype {e.dtype}")
    e = e.astype(np.int64)
    if e.size and (e.min() < 0 or e.max() >= n_points):
        raise InputError(
            f"edges_or_faces indices out of range: found [{e.min()}, {e.max()}] "
            f"for {n_points} points"
        )
    if e.shape[1] == 3:
        e = np.concatenate([e[:, [0, 1]], e[:, [1, 2]], e[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0) if len(e) else e


def _clip_segments(
    p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Liang-Barsky: clip segments ``p0 -> p1`` (``(E, 2)``) to the box ``[lo, hi]``.

    Returns the clipped endpoints and a mask of the segments that intersect it.
    """
    d = p1 - p0
    t0 = np.zeros(len(p0))
    t1 = np.ones(len(p0))
    keep = np.ones(len(p0), dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for a in range(2):
            for q_edge, sign in ((lo[a], -1.0), (hi[a], 1.0)):
                # the clipped part satisfies t * den <= num
                num = sign * (q_edge - p0[:, a])
                den = sign * d[:, a]
                parallel = den == 0
                keep &= ~(parallel & (num < 0))
                t = num / den
                enter = den < 0
                leave = den > 0
                t0 = np.where(enter, np.maximum(t0, t), t0)
                t1 = np.where(leave, np.minimum(t1, t), t1)
    keep &= t0 <= t1
    return p0 + t0[:, None] * d, p0 + t1[:, None] * d, keep


def draw_wireframe(
    image: np.ndarray,
    points_xy: np.ndarray,
    edges_or_faces: np.ndarray,
    color: tuple[float, float, float] | np.ndarray | None = None,
    alpha: float = 0.6,
) -> np.ndarray:
    """Draw 1-pixel lines between points, blended with opacity ``alpha``.

    Each segment is sampled every half pixel or closer; the pixels containing
    the samples are painted once each (overlapping edges do not darken).

    Args:
        image: ``(H, W, 3)`` uint8 or float.
        points_xy: ``(N, 2)`` (or ``(N, 3)``, z ignored) pixel coordinates.
        edges_or_faces: ``(E, 2)`` point-index pairs or ``(F, 3)`` triangles
            (their unique edges are drawn).
        color: ``(3,)`` RGB in the image's range; default cyan.
        alpha: opacity in [0, 1].

    Returns:
        A new ``(H, W, 3)`` image of the input's dtype.
    """
    work, scale = _check_image(image)
    p = _check_points(points_xy)
    col = _color(color, scale, _CYAN)
    if not (np.isfinite(alpha) and 0.0 <= alpha <= 1.0):
        raise InputError(f"alpha must lie in [0, 1], got {alpha!r}")
    e = _edges(edges_or_faces, len(p))
    H, W = work.shape[:2]
    if len(e) == 0:
        return _finish(work, image)
    a, b = p[e[:, 0]], p[e[:, 1]]
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    a, b = a[ok], b[ok]
    a, b, keep = _clip_segments(a, b, np.array([-1.0, -1.0]), np.array([W + 1.0, H + 1.0]))
    a, b = a[keep], b[keep]
    d = b - a
    n = np.ceil(2.0 * np.abs(d).max(axis=1)).astype(np.int64) + 1
    total = int(n.sum())
    if total == 0:
        return _finish(work, image)
    start = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(total) - start) / np.repeat(np.maximum(n - 1, 1), n)
    xs = np.repeat(a[:, 0], n) + t * np.repeat(d[:, 0], n)
    ys = np.repeat(a[:, 1], n) + t * np.repeat(d[:, 1], n)
    ii = np.floor(xs).astype(np.int64)
    jj = np.floor(ys).astype(np.int64)
    inside = (ii >= 0) & (ii < W) & (jj >= 0) & (jj < H)
    hit = np.zeros((H, W), dtype=bool)
    hit[jj[inside], ii[inside]] = True
    work[hit] = (1.0 - alpha) * work[hit] + alpha * col
    return _finish(work, image)


def _paint_segment(
    work: np.ndarray, p0: np.ndarray, p1: np.ndarray, half_width: float, color: np.ndarray
) -> None:
    """Paint (in place) the pixels whose centre is within ``half_width`` of ``p0 -> p1``."""
    H, W = work.shape[:2]
    lo = np.floor(np.minimum(p0, p1) - half_width - 1).astype(np.int64)
    hi = np.ceil(np.maximum(p0, p1) + half_width + 1).astype(np.int64)
    i0, i1 = max(lo[0], 0), min(hi[0], W - 1)
    j0, j1 = max(lo[1], 0), min(hi[1], H - 1)
    if i0 > i1 or j0 > j1:
        return
    cx = np.arange(i0, i1 + 1) + 0.5
    cy = np.arange(j0, j1 + 1)[:, None] + 0.5
    d = p1 - p0
    dd = float(d @ d)
    if dd > 0:
        t = np.clip(((cx - p0[0]) * d[0] + (cy - p0[1]) * d[1]) / dd, 0.0, 1.0)
    else:
        t = np.zeros((len(cy), len(cx)))
    dist2 = (cx - p0[0] - t * d[0]) ** 2 + (cy - p0[1] - t * d[1]) ** 2
    sel = dist2 <= half_width * half_width
    work[j0 : j1 + 1, i0 : i1 + 1][sel] = color


def draw_pose_axes(
    image: np.ndarray,
    rotation: np.ndarray,
    origin_xy: tuple[float, float] | np.ndarray,
    length_px: float = 60.0,
    thickness: float = 2.0,
) -> np.ndarray:
    """Draw a head's x (red), y (green) and z (blue) axes at ``origin_xy``.

    Axis ``k`` of the head is column ``k`` of ``rotation`` (the vision-frame
    head rotation of ``docs/conventions.md`` §3, mapping head-model space into
    the camera frame), projected orthographically: it ends at
    ``origin + length_px * (R[0, k], R[1, k])`` (x right, y down). For a
    frontal head (``R = diag(1, -1, -1)``) x points right, y up and z (toward
    the viewer) has no length. Axes pointing away from the camera are drawn
    first, so nearer ones are on top.

    Args:
        image: ``(H, W, 3)`` uint8 or float.
        rotation: ``(3, 3)`` rotation matrix.
        origin_xy: ``(2,)`` pixel coordinates (corner origin) of the origin.
        length_px: length of a unit axis in pixels.
        thickness: line width in pixels (pixels whose centre lies within
            ``thickness / 2`` of the segment are painted; at least 1 pixel wide).

    Returns:
        A new ``(H, W, 3)`` image of the input's dtype.
    """
    work, scale = _check_image(image)
    R = np.asarray(rotation, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InputError(f"rotation must be a finite (3, 3) matrix, got shape {R.shape}")
    o = np.asarray(origin_xy, dtype=np.float64)
    if o.shape != (2,) or not np.all(np.isfinite(o)):
        raise InputError(f"origin_xy must be a finite (2,) point, got shape {o.shape}")
    if not (np.isfinite(length_px) and np.isfinite(thickness) and thickness > 0):
        raise InputError("length_px must be finite and thickness finite and > 0")
    half = max(thickness / 2.0, 0.5)
    for k in np.argsort(-R[2], kind="stable"):
        end = o + length_px * R[:2, k]
        _paint_segment(work, o, end, half, np.asarray(_AXIS_COLORS[k]) * scale)
    return _finish(work, image)
