"""Tests of the CPU rasteriser and the overlays (``dad3dheads.render``)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from dad3dheads.render import (
    DEFAULT_LIGHTS,
    Light,
    OrthographicCamera,
    PerspectiveCamera,
    RenderResult,
    draw_landmarks,
    draw_pose_axes,
    draw_wireframe,
    render_mesh,
    vertex_normals,
)

FLIP = np.diag([1.0, -1.0, -1.0])  # head-model / graphics frame <-> vision frame


def pixel_camera(W: int = 40, H: int = 32) -> OrthographicCamera:
    """Orthographic camera whose pixels are the x, y coordinates themselves."""
    return OrthographicCamera(scale=1.0, cx=0.0, cy=0.0, width=W, height=H)


def flat(points_xy, z: float = 1.0) -> np.ndarray:
    p = np.asarray(points_xy, dtype=np.float64)
    return np.column_stack([p, np.full(len(p), z)])


def naive_coverage(tri_xy: np.ndarray, W: int, H: int) -> np.ndarray:
    """Pixels whose centre is inside the triangle, in exact rational arithmetic.

    Centres exactly on an edge belong to the triangle when the edge is a top edge
    (horizontal, the triangle below it, y down) or a left edge (the triangle to
    its right).
    """
    P = [(Fraction(float(x)), Fraction(float(y))) for x, y in tri_xy]

    def side(a, b, p):
        return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])

    if side(P[0], P[1], P[2]) == 0:
        return np.zeros((H, W), bool)
    edges = [(P[0], P[1], P[2]), (P[1], P[2], P[0]), (P[2], P[0], P[1])]
    out = np.zeros((H, W), bool)
    for j in range(H):
        for i in range(W):
            c = (Fraction(2 * i + 1, 2), Fraction(2 * j + 1, 2))
            inside = True
            for a, b, other in edges:
                s, s_other = side(a, b, c), side(a, b, other)
                if s == 0:
                    if a[1] == b[1]:
                        owned = other[1] > a[1]  # top edge
                    else:
                        right = (c[0] + 1, c[1])  # a point to the right of c
                        owned = side(a, b, right) * s_other > 0  # left edge
                    if not owned:
                        inside = False
                elif (s > 0) != (s_other > 0):
                    inside = False
            out[j, i] = inside
    return out


# ---------------------------------------------------------------- cameras


def test_perspective_projection_matches_formula():
    rng = np.random.default_rng(0)
    cam = PerspectiveCamera(fx=500.0, fy=450.0, cx=128.0, cy=100.0, width=256, height=200)
    p = rng.normal(size=(50, 3)) + np.array([0.0, 0.0, 4.0])
    q = cam.project(p)
    assert q.shape == (50, 3)
    np.testing.assert_allclose(q[:, 0], 500 * p[:, 0] / p[:, 2] + 128, rtol=1e-12)
    np.testing.assert_allclose(q[:, 1], 450 * p[:, 1] / p[:, 2] + 100, rtol=1e-12)
    np.testing.assert_array_equal(q[:, 2], p[:, 2])
    # the principal point is a corner-origin pixel: the optical axis hits (cx, cy)
    np.testing.assert_allclose(cam.project([[0, 0, 3.0]])[0], [128, 100, 3])


def test_scaled_camera_scales_pixels():
    cam = PerspectiveCamera(300.0, 300.0, 64.0, 60.0, 128, 120)
    p = np.array([[0.1, -0.2, 2.0], [0.3, 0.1, 1.5]])
    np.testing.assert_allclose(cam.scaled(3).project(p)[:, :2], 3 * cam.project(p)[:, :2])
    ortho = OrthographicCamera(10.0, 5.0, 6.0, 20, 20)
    np.testing.assert_allclose(ortho.scaled(2).project(p)[:, :2], 2 * ortho.project(p)[:, :2])


def test_orthographic_projection_and_render():
    cam = OrthographicCamera(scale=10.0, cx=20.0, cy=15.0, width=40, height=30)
    p = np.array([[0.0, 0.0, 5.0], [1.0, -0.5, -2.0]])
    np.testing.assert_allclose(cam.project(p), [[20, 15, 5], [30, 10, -2]])
    # a square x, y in [-1, 1) at z = 3 covers pixel centres 10.5..29.5 x 5.5..24.5
    v = np.array([[-1, -1, 3], [1, -1, 3], [1, 1, 3], [-1, 1, 3]], float)
    r = render_mesh(v, [[0, 1, 2], [0, 2, 3]], cam)
    expected = np.zeros((30, 40), bool)
    expected[5:25, 10:30] = True
    np.testing.assert_array_equal(r.mask > 0, expected)
    np.testing.assert_allclose(r.depth[expected], 3.0)
    assert np.all(np.isinf(r.depth[~expected]))


# ---------------------------------------------------------------- coverage


@pytest.mark.parametrize("seed", range(6))
def test_single_triangle_coverage_equals_naive(seed):
    rng = np.random.default_rng(seed)
    W, H = 40, 32
    tri = rng.uniform([-5, -5], [W + 5, H + 5], size=(3, 2))
    if seed % 2:
        tri = tri[::-1]  # both windings
    r = render_mesh(flat(tri), [[0, 1, 2]], pixel_camera(W, H))
    expected = naive_coverage(tri, W, H)
    assert expected.sum() > 0
    np.testing.assert_array_equal(r.mask > 0, expected)
    np.testing.assert_array_equal(r.face_index, np.where(expected, 0, -1))


@pytest.mark.parametrize(
    "tri",
    [
        [[2.5, 2.5], [12.5, 2.5], [2.5, 12.5]],  # top and left edges, diagonal on centres
        [[12.5, 2.5], [12.5, 12.5], [2.5, 12.5]],  # right and bottom edges
        [[2.5, 12.5], [12.5, 2.5], [2.5, 2.5]],  # the first, other winding
        [[7.5, 1.5], [14.5, 9.5], [0.5, 9.5]],  # apex on top, bottom edge on centres
        [[3.0, 1.5], [20.0, 8.5], [3.0, 15.0]],  # left edge between centres
        [[1.5, 1.5], [18.5, 1.5], [9.5, 1.5]],  # degenerate: nothing
    ],
)
def test_triangle_with_centres_on_edges_follows_top_left_rule(tri):
    W, H = 24, 20
    tri = np.array(tri)
    r = render_mesh(flat(tri), [[0, 1, 2]], pixel_camera(W, H))
    np.testing.assert_array_equal(r.mask > 0, naive_coverage(tri, W, H))


def test_perspective_triangle_coverage_equals_naive():
    rng = np.random.default_rng(7)
    W, H = 48, 40
    cam = PerspectiveCamera(60.0, 55.0, 24.0, 20.0, W, H)
    tri3 = rng.uniform([-0.5, -0.5, 1.5], [0.5, 0.5, 3.0], size=(3, 3))
    xy = np.column_stack([60 * tri3[:, 0] / tri3[:, 2] + 24, 55 * tri3[:, 1] / tri3[:, 2] + 20])
    r = render_mesh(tri3, [[0, 1, 2]], cam)
    np.testing.assert_array_equal(r.mask > 0, naive_coverage(xy, W, H))


def test_shared_edges_are_watertight_without_double_coverage():
    rng = np.random.default_rng(3)
    n = 7  # a 7 x 7 grid of vertices over the square [2.5, 20.5]^2
    g = np.linspace(2.5, 20.5, n)
    X, Y = np.meshgrid(g, g)
    jitter = rng.integers(-2, 3, size=X.shape) / 2.0  # stays on half-integers
    inner = (slice(1, -1), slice(1, -1))
    X[inner] += jitter[inner]
    Y[inner] += jitter.T[inner]
    v = flat(np.column_stack([X.ravel(), Y.ravel()]))
    faces = []
    for a in range(n - 1):
        for b in range(n - 1):
            k = a * n + b
            if rng.random() < 0.5:
                faces += [[k, k + 1, k + n + 1], [k, k + n + 1, k + n]]
            else:
                faces += [[k, k + 1, k + n], [k + 1, k + n + 1, k + n]]
    cam = pixel_camera(24, 24)
    total = sum(render_mesh(v, [f], cam).mask for f in faces)
    assert total.max() == 1.0
    expected = np.zeros((24, 24))
    expected[2:20, 2:20] = 1.0  # left / top boundary centres in, right / bottom out
    np.testing.assert_array_equal(total, expected)
    np.testing.assert_array_equal(render_mesh(v, faces, cam).mask, expected)


# ---------------------------------------------------------------- depth


@pytest.mark.parametrize("order", [(0, 1), (1, 0)])
def test_depth_test_keeps_the_nearest_triangle(order):
    cam = PerspectiveCamera(40.0, 40.0, 16.0, 16.0, 32, 32)
    near_tri = [[-0.5, -0.5, 2.0], [0.5, -0.5, 2.0], [0.0, 0.5, 2.0]]
    far_tri = [[-1.5, -1.5, 3.0], [1.5, -1.5, 3.0], [0.0, 1.5, 3.0]]
    v = np.array(near_tri + far_tri)
    faces = np.array([[0, 1, 2], [3, 4, 5]])[list(order)]
    r = render_mesh(v, faces, cam)
    near_id = order.index(0)
    alone = render_mesh(v, [[0, 1, 2]], cam).mask > 0
    assert alone.sum() > 20
    assert np.all(r.face_index[alone] == near_id)
    np.testing.assert_allclose(r.depth[alone], 2.0, rtol=1e-6)
    rest = (r.mask > 0) & ~alone
    assert rest.sum() > 20
    assert np.all(r.face_index[rest] == 1 - near_id)
    np.testing.assert_allclose(r.depth[rest], 3.0, rtol=1e-6)


def test_depth_and_colour_are_perspective_correct():
    W = H = 48
    fx, fy, cx, cy = 50.0, 45.0, 24.0, 24.0
    cam = PerspectiveCamera(fx, fy, cx, cy, W, H)
    tri = np.array([[-1.0, -1.0, 1.5], [1.5, -0.5, 4.0], [-0.5, 1.2, 2.5]])
    # colours affine in 3D position: perspective-correct interpolation reproduces them
    A = np.array([[0.2, 0.0, 0.1], [0.0, 0.2, 0.05], [0.1, -0.1, 0.1]])
    b = np.array([0.2, 0.3, 0.1])
    colors = tri @ A.T + b
    r = render_mesh(tri, [[0, 1, 2]], cam, vertex_colors=colors, lights=(), ambient=1.0)
    jj, ii = np.nonzero(r.mask > 0)
    assert len(jj) > 100
    rays = np.column_stack([(ii + 0.5 - cx) / fx, (jj + 0.5 - cy) / fy, np.ones(len(ii))])
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    t = (tri[0] @ n) / (rays @ n)
    points = rays * t[:, None]
    np.testing.assert_allclose(r.depth[jj, ii], points[:, 2], rtol=1e-5)
    np.testing.assert_allclose(r.image[jj, ii], points @ A.T + b, atol=1e-5)


def test_far_plane_and_triangles_behind_near_are_dropped():
    cam = PerspectiveCamera(20.0, 20.0, 8.0, 8.0, 16, 16, near=0.5, far=10.0)
    tri = np.array([[-1.0, -1.0, 1.0], [1.0, -1.0, 1.0], [0.0, 1.0, 1.0]])
    assert render_mesh(tri, [[0, 1, 2]], cam).mask.sum() > 0
    assert render_mesh(tri * [1, 1, 20], [[0, 1, 2]], cam).mask.sum() == 0
    behind = tri.copy()
    behind[0, 2] = -1.0
    assert render_mesh(behind, [[0, 1, 2]], cam).mask.sum() == 0


def test_backface_culling_uses_flame_winding():
    # counter-clockwise seen from +z in the y-up model frame: it faces a camera on +z
    model_tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) - 0.3
    v = model_tri @ FLIP.T + [0, 0, 3.0]
    cam = PerspectiveCamera(30.0, 30.0, 16.0, 16.0, 32, 32)
    front = render_mesh(v, [[0, 1, 2]], cam, cull_backfaces=True)
    back = render_mesh(v, [[0, 2, 1]], cam, cull_backfaces=True)
    both = render_mesh(v, [[0, 2, 1]], cam)
    assert front.mask.sum() > 10
    assert back.mask.sum() == 0
    np.testing.assert_array_equal(both.mask, front.mask)
    # two-sided lighting: the reversed winding shades identically
    np.testing.assert_allclose(both.image, front.image, atol=1e-6)
    # outward normals of the vision-frame triangle point to the camera (-z)
    np.testing.assert_allclose(vertex_normals(v, [[0, 1, 2]]), [[0, 0, -1]] * 3, atol=1e-12)


# ---------------------------------------------------------------- the open head


@pytest.fixture(scope="module")
def head():
    from dad3dheads.headmodel import load_head_model

    m = load_head_model("open")
    centre = (m.v_template.min(0) + m.v_template.max(0)) / 2
    v = (m.v_template - centre) @ FLIP.T + [0.0, 0.0, 0.6]
    height = np.ptp(m.v_template[:, 1])
    f = 0.7 * 128 * 0.6 / height
    cam = PerspectiveCamera(f, f, 64.0, 64.0, 128, 128)
    return m, v, cam


def test_open_head_silhouette_agrees_with_projected_vertices(head):
    m, v, cam = head
    r = render_mesh(v, m.faces, cam)
    covered = r.mask > 0
    assert 0.1 < covered.mean() < 0.6
    visible = np.unique(r.face_index[covered])
    tri = v[m.faces[visible]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    front = np.einsum("ij,ij->i", normal, tri.mean(1)) < 0  # faces the camera centre
    assert front.mean() > 0.9
    idx = np.unique(m.faces[visible[front]])
    p = cam.project(v[idx])[:, :2]
    # distance from each projected vertex to the nearest covered pixel square
    jj, ii = np.nonzero(covered)
    best = np.full(len(p), np.inf)
    for lo_x, lo_y in zip(ii, jj, strict=True):
        dx = np.maximum(np.maximum(lo_x - p[:, 0], p[:, 0] - lo_x - 1), 0)
        dy = np.maximum(np.maximum(lo_y - p[:, 1], p[:, 1] - lo_y - 1), 0)
        best = np.minimum(best, np.hypot(dx, dy))
    assert best.max() <= 1.0
    # and the mask lies within the projected vertices' bounding box
    all_p = cam.project(v)
    assert ii.min() + 0.5 >= all_p[:, 0].min() and ii.max() + 0.5 <= all_p[:, 0].max()
    assert jj.min() + 0.5 >= all_p[:, 1].min() and jj.max() + 0.5 <= all_p[:, 1].max()
    # the nearest surface of the head is the nose tip region
    assert r.depth[covered].min() == pytest.approx(v[:, 2].min(), abs=2e-3)


def test_open_head_vertex_colours_and_culling(head):
    from dad3dheads.openhead.appearance import vertex_colors

    m, v, cam = head
    col = vertex_colors(m, tone=2)
    r = render_mesh(v, m.faces, cam, vertex_colors=col, background=(0.0, 0.0, 1.0))
    assert r.image.dtype == np.float32 and r.image.shape == (128, 128, 3)
    assert r.image.min() >= 0.0 and r.image.max() <= 1.0
    np.testing.assert_array_equal(r.image[r.mask == 0], [[0.0, 0.0, 1.0]] * (r.mask == 0).sum())
    culled = render_mesh(v, m.faces, cam, vertex_colors=col, cull_backfaces=True)
    # a closed head: culling back faces leaves the silhouette nearly unchanged
    assert np.mean(culled.mask != r.mask) < 0.01


# ---------------------------------------------------------------- colour and shading


def full_screen_quad(W: int, H: int, z: float = 2.0):
    v = np.array([[0, 0, z], [W, 0, z], [W, H, z], [0, H, z]], float)
    uv = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])  # v up: top row v = 1
    return v, np.array([[0, 1, 2], [0, 2, 3]]), uv


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_constant_texture_gives_its_colour_with_ambient_only(dtype):
    tex = np.zeros((8, 5, 3), dtype)
    tex[:] = [200, 100, 50] if dtype == np.uint8 else [0.2, 0.5, 0.9]
    expected = tex[0, 0] / 255.0 if dtype == np.uint8 else tex[0, 0]
    cam = PerspectiveCamera(30.0, 30.0, 16.0, 16.0, 32, 32)
    v = np.array([[-1.0, -1.0, 2.0], [1.0, -0.8, 3.0], [0.0, 1.0, 2.5]])
    uv = np.array([[0.1, 0.2], [0.9, 0.3], [0.5, 0.95]])
    r = render_mesh(v, [[0, 1, 2]], cam, uv=uv, texture=tex, lights=(), ambient=1.0)
    m = r.mask > 0
    assert m.sum() > 50
    np.testing.assert_allclose(r.image[m], np.broadcast_to(expected, (m.sum(), 3)), atol=1e-6)
    np.testing.assert_array_equal(r.image[~m], 0.0)


def test_texture_sampling_is_exact_at_texel_centres_with_v_up():
    W, H = 20, 12
    rng = np.random.default_rng(1)
    tex = rng.uniform(size=(H, W, 3)).astype(np.float32)
    v, faces, uv = full_screen_quad(W, H)
    r = render_mesh(
        v, faces, pixel_camera(W, H), uv=uv, faces_uv=faces, texture=tex, lights=(), ambient=1.0
    )
    assert np.all(r.mask == 1)
    np.testing.assert_allclose(r.image, tex, atol=1e-5)
    # halfway between texel centres the sample is the bilinear average
    tex2 = np.zeros((1, 2, 3), np.float32)
    tex2[0, 1] = 1.0
    r2 = render_mesh(v, faces, pixel_camera(W, H), uv=uv, texture=tex2, lights=(), ambient=1.0)
    u = (np.arange(W) + 0.5) / W
    expected = np.clip(u * 2 - 0.5, 0, 1)
    np.testing.assert_allclose(r2.image[3, :, 0], expected, atol=1e-5)


def test_constant_vertex_colours_and_default_grey():
    cam = pixel_camera(16, 16)
    v = flat([[1, 1], [15, 2], [3, 14]])
    c = np.tile([0.1, 0.6, 0.3], (3, 1))
    r = render_mesh(v, [[0, 1, 2]], cam, vertex_colors=c, lights=(), ambient=1.0)
    m = r.mask > 0
    np.testing.assert_allclose(r.image[m], np.broadcast_to(c[0], (m.sum(), 3)), atol=1e-6)
    grey = render_mesh(v, [[0, 1, 2]], cam, lights=(), ambient=1.0)
    np.testing.assert_allclose(grey.image[m], 0.7, atol=1e-6)
    u8 = render_mesh(v, [[0, 1, 2]], cam, vertex_colors=np.full((3, 3), 51, np.uint8), lights=())
    np.testing.assert_allclose(u8.image[m], 0.2 * 0.35, atol=1e-6)


def test_lambert_and_blinn_phong_values_on_a_frontal_plane():
    W, H = 10, 10
    v, faces, _ = full_screen_quad(W, H)
    albedo = np.array([0.5, 0.4, 0.2])
    light = Light((0.0, 0.0, -2.0), color=(1.0, 0.5, 1.0), intensity=0.8)
    r = render_mesh(
        v,
        faces,
        pixel_camera(W, H),
        vertex_colors=np.tile(albedo, (4, 1)),
        lights=[light],
        ambient=0.2,
        specular=0.1,
        shininess=7.0,
    )
    # n = l = v = h = (0, 0, -1): colour = albedo * (ambient + c) + c * specular
    c = np.array([1.0, 0.5, 1.0]) * 0.8
    expected = albedo * 0.2 + c * (albedo + 0.1)
    np.testing.assert_allclose(r.image.reshape(-1, 3), np.tile(expected, (W * H, 1)), atol=1e-6)
    # a light from behind the surface only leaves the ambient term
    back = render_mesh(
        v, faces, pixel_camera(W, H), vertex_colors=np.tile(albedo, (4, 1)),
        lights=[Light((0.0, 0.0, 1.0))], ambient=0.2,
    )  # fmt: skip
    np.testing.assert_allclose(back.image[5, 5], albedo * 0.2, atol=1e-6)
    assert len(DEFAULT_LIGHTS) == 2


def test_backgrounds():
    cam = pixel_camera(12, 10)
    v = flat([[2, 2], [10, 2], [2, 8]])
    img = np.random.default_rng(0).integers(0, 256, size=(10, 12, 3), dtype=np.uint8)
    r = render_mesh(v, [[0, 1, 2]], cam, background=img)
    empty = r.mask == 0
    np.testing.assert_allclose(r.image[empty], img[empty] / 255.0, atol=1e-6)
    r2 = render_mesh(v, [[0, 1, 2]], cam, background=(0.25, 0.5, 1.0))
    np.testing.assert_allclose(r2.image[empty], [[0.25, 0.5, 1.0]] * empty.sum())
    np.testing.assert_array_equal(render_mesh(v, [[0, 1, 2]], cam).image[empty], 0.0)


# ---------------------------------------------------------------- anti-aliasing


def test_antialias_mask_is_fractional_at_edges_and_one_inside():
    W = H = 30
    cam = pixel_camera(W, H)
    # the square [10.5, 20.5]^2: its edges cut pixels 10 and 20 in half
    v = flat([[10.5, 10.5], [20.5, 10.5], [20.5, 20.5], [10.5, 20.5]], z=4.0)
    faces = [[0, 1, 2], [0, 2, 3]]
    r = render_mesh(v, faces, cam, antialias=2, vertex_colors=np.ones((4, 3)), lights=(),
                    ambient=1.0, background=(0.0, 0.0, 0.5))  # fmt: skip
    assert isinstance(r, RenderResult)
    assert r.mask.shape == (H, W) and r.image.shape == (H, W, 3)
    np.testing.assert_array_equal(r.mask[11:20, 11:20], 1.0)
    np.testing.assert_array_equal(r.mask[11:20, 10], 0.5)
    np.testing.assert_array_equal(r.mask[11:20, 20], 0.5)
    np.testing.assert_array_equal(r.mask[10, 11:20], 0.5)
    assert r.mask[10, 10] == 0.25 and r.mask[20, 20] == 0.25
    assert r.mask[:9].sum() == 0 and r.mask[22:].sum() == 0
    # coverage-weighted blend of the surface (white) and the background
    m = r.mask[..., None]
    np.testing.assert_allclose(r.image, m * 1.0 + (1 - m) * [0.0, 0.0, 0.5], atol=1e-6)
    # depth / face index of the nearest sample: defined wherever any sample is covered
    partial = r.mask > 0
    np.testing.assert_allclose(r.depth[partial], 4.0)
    assert np.all(r.face_index[partial] >= 0) and np.all(r.face_index[~partial] == -1)
    assert np.all(np.isinf(r.depth[~partial]))
    # antialias=1: binary
    assert set(np.unique(render_mesh(v, faces, cam).mask)) == {0.0, 1.0}


def test_antialias_on_the_head_is_fractional_on_the_silhouette(head):
    m, v, cam = head
    r1 = render_mesh(v, m.faces, cam)
    r3 = render_mesh(v, m.faces, cam, antialias=3)
    frac = (r3.mask > 0) & (r3.mask < 1)
    assert frac.sum() > 50
    assert abs(r3.mask.sum() - r1.mask.sum()) < 0.02 * r1.mask.sum()
    inside = r1.mask > 0
    assert np.mean(r3.mask[inside] == 1.0) > 0.9


# ---------------------------------------------------------------- overlays


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_draw_landmarks(dtype):
    img = np.zeros((30, 40, 3), dtype)
    before = img.copy()
    color = (255, 0, 0) if dtype == np.uint8 else (1.0, 0.0, 0.0)
    out = draw_landmarks(img, [[10.5, 20.5], [100.0, 5.0], [np.nan, 1.0]], color, radius=1.0)
    np.testing.assert_array_equal(img, before)
    assert out.dtype == dtype and out.shape == img.shape
    painted = np.argwhere(out[..., 0] > 0)
    expected = {(20, 10), (19, 10), (21, 10), (20, 9), (20, 11)}  # centre within 1 px
    assert {tuple(p) for p in painted} == expected
    assert out[20, 10, 0] == (255 if dtype == np.uint8 else 1.0)
    # tiny radius: still the pixel containing the point
    tiny = draw_landmarks(img, [[3.9, 7.1]], color, radius=0.0)
    assert {tuple(p) for p in np.argwhere(tiny[..., 0] > 0)} == {(7, 3)}


def test_draw_wireframe():
    img = np.full((20, 30, 3), 100, np.uint8)
    before = img.copy()
    pts = np.array([[2.5, 5.5], [12.5, 5.5], [12.5, 15.5]])
    out = draw_wireframe(img, pts, [[0, 1, 2]], color=(200, 200, 200), alpha=0.5)
    np.testing.assert_array_equal(img, before)
    np.testing.assert_array_equal(out[5, 2:13], 150)  # the top edge, half blended
    np.testing.assert_array_equal(out[5:16, 12], 150)  # the vertical edge
    assert np.all(out[0:4] == 100) and np.all(out[17:] == 100)
    assert np.all(out[:, 14:] == 100)
    # edges as pairs, float image, segment partly outside the image
    f = draw_wireframe(np.zeros((20, 30, 3)), pts, [[0, 1]], color=(1, 0, 0), alpha=1.0)
    assert f[5, 2:13, 0].min() == 1.0 and f[..., 0].sum() == 11
    far = draw_wireframe(np.zeros((20, 30, 3)), [[-1e6, 3.5], [1e6, 3.5]], [[0, 1]], alpha=1.0)
    assert np.all(far[3].sum(-1) > 0) and far[:3].sum() == 0


def test_draw_pose_axes():
    img = np.zeros((100, 100, 3), np.float64)
    before = img.copy()
    out = draw_pose_axes(img, np.eye(3), (50.5, 50.5), length_px=30)
    np.testing.assert_array_equal(img, before)
    np.testing.assert_array_equal(out[50, 78], [1, 0, 0])  # x: right, red
    np.testing.assert_array_equal(out[78, 50], [0, 1, 0])  # y: down, green
    assert out[20:48, :, 1].sum() == 0 and out[:, 20:48, 0].sum() == 0
    # frontal head R = diag(1, -1, -1): y (green) points up
    frontal = draw_pose_axes(img, FLIP, (50.5, 50.5), length_px=30)
    np.testing.assert_array_equal(frontal[22, 50], [0, 1, 0])
    assert frontal[60:, :, 1].sum() == 0
    # yaw by 90 degrees about the vertical axis: the head's z (blue) points right
    yaw = FLIP @ np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    turned = draw_pose_axes(np.zeros((100, 100, 3), np.uint8), yaw, (50.5, 50.5), 30)
    np.testing.assert_array_equal(turned[50, 78], [0, 0, 255])


# ---------------------------------------------------------------- bad inputs


def test_bad_inputs_raise_value_errors():
    cam = pixel_camera(8, 8)
    v = flat([[1, 1], [6, 1], [1, 6]])
    f = [[0, 1, 2]]
    with pytest.raises(ValueError, match=r"vertices must have shape \(V, 3\)"):
        render_mesh(v[:, :2], f, cam)
    with pytest.raises(ValueError, match=r"faces must have shape \(F, 3\)"):
        render_mesh(v, [[0, 1, 2, 0]], cam)
    with pytest.raises(ValueError, match="out of range"):
        render_mesh(v, [[0, 1, 3]], cam)
    with pytest.raises(ValueError, match="integers"):
        render_mesh(v, [[0.0, 1.0, 2.0]], cam)
    with pytest.raises(ValueError, match=r"vertex_colors must have shape \(3, 3\)"):
        render_mesh(v, f, cam, vertex_colors=np.ones((2, 3)))
    with pytest.raises(ValueError, match="texture needs uv"):
        render_mesh(v, f, cam, texture=np.ones((2, 2, 3)))
    with pytest.raises(ValueError, match=r"texture must have shape"):
        render_mesh(v, f, cam, texture=np.ones((2, 2)), uv=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="faces_uv is required"):
        render_mesh(v, f, cam, texture=np.ones((2, 2, 3)), uv=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="either vertex_colors or texture"):
        render_mesh(v, f, cam, texture=np.ones((2, 2, 3)), uv=np.zeros((3, 2)),
                    vertex_colors=np.ones((3, 3)))  # fmt: skip
    with pytest.raises(ValueError, match="background"):
        render_mesh(v, f, cam, background=np.zeros((4, 4, 3)))
    with pytest.raises(ValueError, match="background values"):
        render_mesh(v, f, cam, background=(0, 128, 255))
    with pytest.raises(ValueError, match="antialias"):
        render_mesh(v, f, cam, antialias=0)
    with pytest.raises(ValueError, match="camera"):
        render_mesh(v, f, "camera")
    with pytest.raises(ValueError, match="width"):
        PerspectiveCamera(10.0, 10.0, 4.0, 4.0, 0, 8)
    with pytest.raises(ValueError, match="near < far"):
        PerspectiveCamera(10.0, 10.0, 4.0, 4.0, 8, 8, near=1.0, far=0.5)
    with pytest.raises(ValueError, match="light direction"):
        Light((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"image must have shape \(H, W, 3\)"):
        draw_landmarks(np.zeros((4, 4)), [[1.0, 1.0]])
    with pytest.raises(ValueError, match="points_xy"):
        draw_landmarks(np.zeros((4, 4, 3)), [1.0, 1.0])
    with pytest.raises(ValueError, match="edges_or_faces"):
        draw_wireframe(np.zeros((4, 4, 3)), np.zeros((3, 2)), [[0, 1, 2, 3]])
    with pytest.raises(ValueError, match="out of range"):
        draw_wireframe(np.zeros((4, 4, 3)), np.zeros((3, 2)), [[0, 5]])
    with pytest.raises(ValueError, match=r"rotation must be a finite \(3, 3\)"):
        draw_pose_axes(np.zeros((4, 4, 3)), np.eye(2), (1.0, 1.0))


def test_empty_mesh_and_inputs_untouched():
    cam = pixel_camera(8, 6)
    r = render_mesh(np.zeros((0, 3)), np.zeros((0, 3), int), cam, background=(0.1, 0.2, 0.3))
    assert r.face_index.dtype == np.int32 and np.all(r.face_index == -1)
    assert r.depth.dtype == np.float32 and np.all(np.isinf(r.depth))
    np.testing.assert_allclose(r.image, np.broadcast_to([0.1, 0.2, 0.3], (6, 8, 3)), atol=1e-7)
    v = flat([[1, 1], [6, 1], [1, 5]])
    v0 = v.copy()
    render_mesh(v, [[0, 1, 2]], cam, antialias=2)
    np.testing.assert_array_equal(v, v0)
