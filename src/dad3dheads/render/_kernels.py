"""Numba kernels of the rasteriser: triangle scan conversion and deferred shading.

Internal: the arguments are already validated and of fixed dtypes (float64
geometry, int64 faces, float32 buffers and texture) by
:func:`dad3dheads.render.rasterize.render_mesh`, so each kernel compiles once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["rasterize", "shade"]


@njit(cache=True, fastmath=False, error_model="numpy")
def _edge_setup(
    ax: float, ay: float, bx: float, by: float
) -> tuple[float, float, float, float, float, bool]:  # pragma: no cover - compiled
    """Canonical form of the directed edge a -> b.

    The edge function is evaluated from the lexicographically smaller endpoint
    and negated when needed, so two triangles sharing an edge compute exactly
    opposite values at every sample (watertight, no double coverage). The tie
    flag implements the top-left rule for triangles of positive signed area
    ``(x1-x0)(y2-y0) - (y1-y0)(x2-x0)`` in y-down pixels (clockwise on screen):
    a sample exactly on the edge belongs to the triangle when the edge is a
    left edge (``dy < 0``) or a top edge (``dy == 0`` and ``dx > 0``).
    """
    dx = bx - ax
    dy = by - ay
    tie = dy < 0.0 or (dy == 0.0 and dx > 0.0)
    if ax < bx or (ax == bx and ay < by):
        return ax, ay, bx - ax, by - ay, 1.0, tie
    return bx, by, ax - bx, ay - by, -1.0, tie


@njit(cache=True, fastmath=False, error_model="numpy")
def rasterize(
    px: np.ndarray,
    py: np.ndarray,
    pz: np.ndarray,
    pw: np.ndarray,
    valid: np.ndarray,
    faces: np.ndarray,
    cull: bool,
    front_sign: float,
    zmin: float,
    zmax: float,
    depth: np.ndarray,
    face_index: np.ndarray,
    weights: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Scan-convert triangles into depth, face-index and weight buffers.

    Args:
        px, py: ``(V,)`` float64 pixel coordinates (corner origin).
        pz: ``(V,)`` float64 camera depth.
        pw: ``(V,)`` float64 interpolation weight per vertex: ``1 / z`` for a
            perspective camera (perspective-correct), 1 for orthographic.
        valid: ``(V,)`` bool; triangles with an invalid vertex are skipped.
        faces: ``(F, 3)`` int64.
        cull: skip back-facing triangles.
        front_sign: +1 or -1; a triangle faces the camera when its pixel-space
            signed area times ``front_sign`` is positive.
        zmin, zmax: depth range kept.
        depth: ``(H, W)`` float64, initialised to inf; nearest depth.
        face_index: ``(H, W)`` int32, initialised to -1.
        weights: ``(H, W, 3)`` float32; perspective-correct barycentric weights
            of the winning triangle's corners, in the order of ``faces``.
    """
    H, W = depth.shape
    for f in range(faces.shape[0]):
        i0 = faces[f, 0]
        i1 = faces[f, 1]
        i2 = faces[f, 2]
        if not (valid[i0] and valid[i1] and valid[i2]):
            continue
        x0 = px[i0]
        y0 = py[i0]
        x1 = px[i1]
        y1 = py[i1]
        x2 = px[i2]
        y2 = py[i2]
        area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        if not (area != 0.0 and math.isfinite(area)):
            continue
        if cull and area * front_sign <= 0.0:
            continue
        # bounding box of the pixel centres (i + 0.5, j + 0.5) it may cover
        xlo = min(x0, min(x1, x2))
        xhi = max(x0, max(x1, x2))
        ylo = min(y0, min(y1, y2))
        yhi = max(y0, max(y1, y2))
        imin = max(0, math.ceil(max(xlo - 0.5, -1.0)))
        imax = min(W - 1, math.floor(min(xhi - 0.5, W + 1.0)))
        jmin = max(0, math.ceil(max(ylo - 0.5, -1.0)))
        jmax = min(H - 1, math.floor(min(yhi - 0.5, H + 1.0)))
        if imin > imax or jmin > jmax:
            continue
        # make the signed area positive (clockwise on screen) by swapping corners 1 and 2
        swapped = area < 0.0
        if swapped:
            x1, x2 = x2, x1
            y1, y2 = y2, y1
            area = -area
            c1 = i2
            c2 = i1
        else:
            c1 = i1
            c2 = i2
        # edge k is opposite corner k
        a0x, a0y, d0x, d0y, s0, t0 = _edge_setup(x1, y1, x2, y2)
        a1x, a1y, d1x, d1y, s1, t1 = _edge_setup(x2, y2, x0, y0)
        a2x, a2y, d2x, d2y, s2, t2 = _edge_setup(x0, y0, x1, y1)
        inv_area = 1.0 / area
        w0 = pw[i0]
        w1 = pw[c1]
        w2 = pw[c2]
        z0 = pz[i0]
        z1 = pz[c1]
        z2 = pz[c2]
        for j in range(jmin, jmax + 1):
            sy = j + 0.5
            for i in range(imin, imax + 1):
                sx = i + 0.5
                e0 = s0 * (d0x * (sy - a0y) - d0y * (sx - a0x))
                if e0 < 0.0 or (e0 == 0.0 and not t0):
                    continue
                e1 = s1 * (d1x * (sy - a1y) - d1y * (sx - a1x))
                if e1 < 0.0 or (e1 == 0.0 and not t1):
                    continue
                e2 = s2 * (d2x * (sy - a2y) - d2y * (sx - a2x))
                if e2 < 0.0 or (e2 == 0.0 and not t2):
                    continue
                q0 = e0 * inv_area * w0
                q1 = e1 * inv_area * w1
                q2 = e2 * inv_area * w2
                s = q0 + q1 + q2
                if not s > 0.0:
                    continue
                z = (q0 * z0 + q1 * z1 + q2 * z2) / s
                if z < zmin or z > zmax or not z < depth[j, i]:
                    continue
                depth[j, i] = z
                face_index[j, i] = f
                inv_s = 1.0 / s
                weights[j, i, 0] = q0 * inv_s
                if swapped:
                    weights[j, i, 1] = q2 * inv_s
                    weights[j, i, 2] = q1 * inv_s
                else:
                    weights[j, i, 1] = q1 * inv_s
                    weights[j, i, 2] = q2 * inv_s


@njit(cache=True, fastmath=False, error_model="numpy")
def _sample_bilinear(
    texture: np.ndarray, u: float, v: float, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Bilinear texture lookup; ``v`` points UP (texture row ``(1 - v) * Ht``).

    Texel ``(c, r)`` is centred at ``((c + 0.5) / Wt, 1 - (r + 0.5) / Ht)``;
    outside the texture the edge texels are repeated (clamp to edge).
    """
    Ht = texture.shape[0]
    Wt = texture.shape[1]
    x = u * Wt - 0.5
    y = (1.0 - v) * Ht - 0.5
    if not (math.isfinite(x) and math.isfinite(y)):
        x = 0.0
        y = 0.0
    x = min(max(x, -1.0), Wt + 0.0)
    y = min(max(y, -1.0), Ht + 0.0)
    xf = math.floor(x)
    yf = math.floor(y)
    ax = x - xf
    ay = y - yf
    c0 = min(max(int(xf), 0), Wt - 1)
    c1 = min(max(int(xf) + 1, 0), Wt - 1)
    r0 = min(max(int(yf), 0), Ht - 1)
    r1 = min(max(int(yf) + 1, 0), Ht - 1)
    for ch in range(3):
        top = texture[r0, c0, ch] * (1.0 - ax) + texture[r0, c1, ch] * ax
        bot = texture[r1, c0, ch] * (1.0 - ax) + texture[r1, c1, ch] * ax
        out[ch] = top * (1.0 - ay) + bot * ay


@njit(cache=True, fastmath=False, error_model="numpy")
def _ipow(x: float, n: int) -> float:  # pragma: no cover - compiled
    """``x ** n`` for an integer ``n >= 0`` by repeated squaring (faster than pow)."""
    result = 1.0
    while n > 0:
        if n & 1:
            result *= x
        x *= x
        n >>= 1
    return result


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _interpolate(
    values: np.ndarray, a: int, b: int, c: int, w: tuple[float, float, float]
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Rows ``a, b, c`` of the ``(N, 3)`` ``values`` blended with the weights ``w``."""
    wa, wb, wc = w
    return (
        wa * values[a, 0] + wb * values[b, 0] + wc * values[c, 0],
        wa * values[a, 1] + wb * values[b, 1] + wc * values[c, 1],
        wa * values[a, 2] + wb * values[b, 2] + wc * values[c, 2],
    )


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _view_direction(
    perspective: bool,
    depth: np.ndarray,
    j: int,
    i: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Unit vector from the surface seen at pixel ``(i, j)`` toward the camera centre.

    ``(0, 0, -1)`` for an orthographic camera, or where the ray has no length.
    """
    if not perspective:
        return 0.0, 0.0, -1.0
    z = depth[j, i]
    vx = -((i + 0.5 - cx) / fx) * z
    vy = -((j + 0.5 - cy) / fy) * z
    vz = -z
    vn = math.sqrt(vx * vx + vy * vy + vz * vz)
    if vn > 0.0:
        return vx / vn, vy / vn, vz / vn
    return 0.0, 0.0, -1.0


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _surface_normal(
    normals: np.ndarray,
    a: int,
    b: int,
    c: int,
    w: tuple[float, float, float],
    v: tuple[float, float, float],
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """The normals of corners ``a, b, c`` blended with the weights ``w``, made unit.

    Flipped toward the view vector ``v`` when it faces away (two-sided
    lighting); ``v`` itself where the interpolated normal vanishes.
    """
    vx, vy, vz = v
    nx, ny, nz = _interpolate(normals, a, b, c, w)
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn > 0.0:
        nx /= nn
        ny /= nn
        nz /= nn
    else:
        nx, ny, nz = vx, vy, vz
    if nx * vx + ny * vy + nz * vz < 0.0:
        return -nx, -ny, -nz
    return nx, ny, nz


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _texture_color(
    texture: np.ndarray,
    uv: np.ndarray,
    faces_uv: np.ndarray,
    f: int,
    w: tuple[float, float, float],
    tex: np.ndarray,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Texture colour of face ``f`` at the barycentric weights ``w`` (:func:`_sample_bilinear`).

    ``tex`` is a ``(3,)`` float64 scratch buffer for the lookup.
    """
    wa, wb, wc = w
    ta = faces_uv[f, 0]
    tb = faces_uv[f, 1]
    tc = faces_uv[f, 2]
    u = wa * uv[ta, 0] + wb * uv[tb, 0] + wc * uv[tc, 0]
    v = wa * uv[ta, 1] + wb * uv[tb, 1] + wc * uv[tc, 1]
    _sample_bilinear(texture, u, v, tex)
    return tex[0], tex[1], tex[2]


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _blinn_phong(
    albedo: tuple[float, float, float],
    n: tuple[float, float, float],
    v: tuple[float, float, float],
    light_dirs: np.ndarray,
    light_colors: np.ndarray,
    ambient: float,
    specular: float,
    shininess: float,
    int_shininess: int,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Unclipped RGB of ``albedo`` with unit normal ``n``, seen along the unit vector ``v``.

    ``albedo * ambient + sum_l c_l (albedo * max(0, n.l) + specular * max(0, n.h)^shininess)``
    with the specular term only where ``n.l > 0`` and ``h = normalise(l + v)``;
    the power by repeated squaring where ``int_shininess >= 0`` (it then
    equals ``shininess``).
    """
    br, bg, bb = albedo
    nx, ny, nz = n
    vx, vy, vz = v
    r = br * ambient
    g = bg * ambient
    bl = bb * ambient
    for k in range(light_dirs.shape[0]):
        lx = light_dirs[k, 0]
        ly = light_dirs[k, 1]
        lz = light_dirs[k, 2]
        ndl = nx * lx + ny * ly + nz * lz
        if ndl <= 0.0:
            continue
        spec = 0.0
        if specular != 0.0:
            hx = lx + vx
            hy = ly + vy
            hz = lz + vz
            hn = math.sqrt(hx * hx + hy * hy + hz * hz)
            if hn > 0.0:
                ndh = (nx * hx + ny * hy + nz * hz) / hn
                if ndh > 0.0:
                    if int_shininess >= 0:
                        spec = specular * _ipow(ndh, int_shininess)
                    else:
                        spec = specular * ndh**shininess
        r += light_colors[k, 0] * (br * ndl + spec)
        g += light_colors[k, 1] * (bg * ndl + spec)
        bl += light_colors[k, 2] * (bb * ndl + spec)
    return r, g, bl


@njit(cache=True, fastmath=False, error_model="numpy")
def shade(
    face_index: np.ndarray,
    weights: np.ndarray,
    depth: np.ndarray,
    faces: np.ndarray,
    normals: np.ndarray,
    color_mode: int,
    const_color: np.ndarray,
    vertex_colors: np.ndarray,
    uv: np.ndarray,
    faces_uv: np.ndarray,
    texture: np.ndarray,
    perspective: bool,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    light_dirs: np.ndarray,
    light_colors: np.ndarray,
    ambient: float,
    specular: float,
    shininess: float,
    image: np.ndarray,
    mask: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Deferred shading of the covered pixels: :func:`_blinn_phong`, clipped to [0, 1].

    ``v`` is the unit vector toward the camera centre (:func:`_view_direction`)
    and ``n`` the interpolated vertex normal, flipped toward the camera when it
    faces away (two-sided, :func:`_surface_normal`).

    Args:
        face_index, weights, depth: outputs of :func:`rasterize`.
        faces: ``(F, 3)`` int64.
        normals: ``(V, 3)`` float64 unit vertex normals.
        color_mode: 0 constant ``const_color``, 1 ``vertex_colors``, 2 texture.
        const_color: ``(3,)`` float64.
        vertex_colors: ``(V, 3)`` float64 (mode 1).
        uv: ``(T, 2)`` float64, faces_uv ``(F, 3)`` int64, texture
            ``(Ht, Wt, 3)`` float32 (mode 2).
        perspective: view rays through the pixel (True) or along +z (False).
        fx, fy, cx, cy: intrinsics used to rebuild the view ray (perspective).
        light_dirs: ``(L, 3)`` float64 unit vectors toward the lights.
        light_colors: ``(L, 3)`` float64 colour times intensity.
        ambient, specular, shininess: material.
        image: ``(H, W, 3)`` float32 output, zero where empty (premultiplied).
        mask: ``(H, W)`` float32 output coverage (0 or 1).
    """
    H, W = face_index.shape
    int_shininess = -1
    if shininess == math.floor(shininess) and 0.0 <= shininess <= 256.0:
        int_shininess = int(shininess)
    tex = np.empty(3)
    for j in range(H):
        for i in range(W):
            f = face_index[j, i]
            if f < 0:
                continue
            a = faces[f, 0]
            b = faces[f, 1]
            c = faces[f, 2]
            w = (weights[j, i, 0], weights[j, i, 1], weights[j, i, 2])
            v = _view_direction(perspective, depth, j, i, fx, fy, cx, cy)
            n = _surface_normal(normals, a, b, c, w, v)
            if color_mode == 1:
                albedo = _interpolate(vertex_colors, a, b, c, w)
            elif color_mode == 2:
                albedo = _texture_color(texture, uv, faces_uv, f, w, tex)
            else:
                albedo = (const_color[0], const_color[1], const_color[2])
            r, g, bl = _blinn_phong(
                albedo, n, v, light_dirs, light_colors, ambient, specular, shininess, int_shininess
            )
            image[j, i, 0] = min(max(r, 0.0), 1.0)
            image[j, i, 1] = min(max(g, 0.0), 1.0)
            image[j, i, 2] = min(max(bl, 0.0), 1.0)
            mask[j, i] = 1.0


@njit(cache=True, fastmath=False, error_model="numpy")
def resolve(
    k: int,
    image: np.ndarray,
    mask: np.ndarray,
    depth: np.ndarray,
    face_index: np.ndarray,
    out_image: np.ndarray,
    out_mask: np.ndarray,
    out_depth: np.ndarray,
    out_face: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Reduce ``k x k`` supersampled buffers to one pixel each.

    Image and mask are box-filtered (averaged); depth and face index are those
    of the nearest sample (the first one in row-major order on ties).

    Args:
        k: supersampling factor.
        image: ``(H k, W k, 3)`` float32; mask ``(H k, W k)`` float32.
        depth: ``(H k, W k)`` float64; face_index ``(H k, W k)`` int32.
        out_image, out_mask, out_depth, out_face: ``(H, W, 3)`` float32,
            ``(H, W)`` float32, ``(H, W)`` float32, ``(H, W)`` int32 outputs.
    """
    H, W = out_mask.shape
    inv = 1.0 / (k * k)
    for j in range(H):
        for i in range(W):
            r = 0.0
            g = 0.0
            b = 0.0
            m = 0.0
            best = np.inf
            bf = -1
            for dj in range(k):
                y = j * k + dj
                for di in range(k):
                    x = i * k + di
                    r += image[y, x, 0]
                    g += image[y, x, 1]
                    b += image[y, x, 2]
                    m += mask[y, x]
                    if depth[y, x] < best:
                        best = depth[y, x]
                        bf = face_index[y, x]
            out_image[j, i, 0] = r * inv
            out_image[j, i, 1] = g * inv
            out_image[j, i, 2] = b * inv
            out_mask[j, i] = min(m * inv, 1.0)
            out_depth[j, i] = best
            out_face[j, i] = bf
