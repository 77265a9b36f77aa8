"""Landmarks, vertex sets, keypoint regions and appearance of the open head model.

Chosen once, geometrically, on the template (the mean head) and stored in
the model file, so :class:`~dad3dheads.headmodel.HeadAssets` serves this
model exactly as it serves FLAME. Left/right pairs are constructed on the
subject's right side (x < 0) and MIRRORED through the mesh's symmetric
topology, so pairs are exact mirror images on a symmetric head.

The 68 landmarks follow the iBUG / benchmark order:

* 0-16 jaw contour, image left to right (subject's right to left): the
  frontal silhouette of the face (ears and neck excluded) from the height of
  the outer eye corners around the chin, evenly spaced by arc length;
* 17-26 brows (lateral to medial on the right, medial to lateral on the left),
  an arch above the eye opening;
* 27-30 nose bridge (nasion to tip on the midline), 31-35 nose base
  (alar bases, subnasale);
* 36-47 eyes: corners and lid points on the eye openings of the skin mesh;
* 48-59 outer lips (corners and vermilion border from the MPFB lips mask),
  60-67 inner lips (the mouth opening of the skin mesh).
"""

from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import InputError
from ..headmodel.assets import (
    HeadAssets,
    LandmarkEmbedding,
    assets_to_extras,
)
from ..headmodel.model import HeadModelData

log = logging.getLogger(__name__)

Point = tuple[int, np.ndarray]  # (face index, barycentric)
#: skin vertices with more skinning weight than this on the root joint are "neck"
NECK_WEIGHT = 0.3


class SurfaceTools:
    """Queries on the skin surface of a mesh: rays, loops, embeddings, mirror map."""

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        skin_faces: np.ndarray,
        mirror_reference: np.ndarray | None = None,
    ) -> None:
        self.v = vertices
        self.f = faces
        self.skin = skin_faces  # indices into faces
        self.vertex_faces: dict[int, list[int]] = defaultdict(list)
        for fi in skin_faces:
            for vi in faces[fi]:
                self.vertex_faces[int(vi)].append(int(fi))
        self.mirror = self._mirror_map(vertices if mirror_reference is None else mirror_reference)
        self._face_lookup = {frozenset(map(int, faces[fi])): int(fi) for fi in skin_faces}

    @staticmethod
    def _mirror_map(reference: np.ndarray) -> np.ndarray:
        """Vertex -> its mirror-image vertex, found on a symmetric reference mesh."""
        from ..headmodel.symmetry import mirror_map

        return mirror_map(reference)

    # -- embeddings ---------------------------------------------------------
    def at_vertex(self, vi: int) -> Point:
        fi = self.vertex_faces[int(vi)][0]
        b = (self.f[fi] == vi).astype(float)
        return fi, b

    def on_edge(self, a: int, b: int, t: float) -> Point:
        """Point ``(1 - t) a + t b`` on the edge ``a-b``."""
        for fi in self.vertex_faces[int(a)]:
            tri = self.f[fi]
            if b in tri:
                bc = np.zeros(3)
                bc[list(tri).index(a)] = 1.0 - t
                bc[list(tri).index(b)] = t
                return fi, bc
        raise InputError(f"no skin face holds edge {a}-{b}")

    def position(self, p: Point) -> np.ndarray:
        fi, bc = p
        return bc @ self.v[self.f[fi]]

    def mirrored(self, p: Point) -> Point:
        fi, bc = p
        tri = [int(self.mirror[v]) for v in self.f[fi]]
        fj = self._face_lookup.get(frozenset(tri))
        if fj is None:
            raise InputError(f"face {fi} has no mirror-image face")
        new = np.zeros(3)
        for k, v in enumerate(tri):
            new[list(self.f[fj]).index(v)] = bc[k]
        return fj, new

    # -- rays ----------------------------------------------------------------
    def ray_front(self, x: float, y: float, faces: np.ndarray | None = None) -> Point:
        """First hit of the ray from ``(x, y, +inf)`` toward -z on the skin."""
        faces = self.skin if faces is None else faces
        tri = self.v[self.f[faces]]  # (F, 3, 3)
        # barycentric in the xy-plane
        a, b, c = tri[:, 0, :2], tri[:, 1, :2], tri[:, 2, :2]
        p = np.array([x, y])
        v0, v1, v2 = b - a, c - a, p - a
        d00 = (v0 * v0).sum(1)
        d01 = (v0 * v1).sum(1)
        d11 = (v1 * v1).sum(1)
        d20 = (v2 * v0).sum(1)
        d21 = (v2 * v1).sum(1)
        den = d00 * d11 - d01 * d01
        ok = np.abs(den) > 1e-18
        den = np.where(ok, den, 1.0)
        wb = (d11 * d20 - d01 * d21) / den
        wc = (d00 * d21 - d01 * d20) / den
        wa = 1 - wb - wc
        inside = ok & (wa >= -1e-9) & (wb >= -1e-9) & (wc >= -1e-9)
        if not inside.any():
            raise InputError(f"the frontal ray at ({x:.4f}, {y:.4f}) misses the surface")
        z = wa * tri[:, 0, 2] + wb * tri[:, 1, 2] + wc * tri[:, 2, 2]
        z = np.where(inside, z, -np.inf)
        k = int(np.argmax(z))
        return int(faces[k]), np.array([wa[k], wb[k], wc[k]])

    def closest_vertex(self, point: np.ndarray, candidates: np.ndarray) -> int:
        d = np.linalg.norm(self.v[candidates] - point, axis=1)
        return int(candidates[np.argmin(d)])


def boundary_loops(faces: np.ndarray) -> list[list[int]]:
    """Closed loops of boundary edges (edges used by one face), as vertex lists."""
    count: dict[tuple[int, int], int] = defaultdict(int)
    directed: dict[int, int] = {}
    for tri in faces:
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            count[(min(a, b), max(a, b))] += 1
    for tri in faces:
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            if count[(min(a, b), max(a, b))] == 1:
                directed[a] = b
    loops, seen = [], set()
    for start in directed:
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen and v in directed:
            seen.add(v)
            loop.append(v)
            v = directed[v]
        loops.append(loop)
    return loops


def _arc(points: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(d)])


def _sample_polyline(tools: SurfaceTools, verts: list[int], fractions: np.ndarray) -> list[Point]:
    """Points at arc-length ``fractions`` (0..1) along a vertex polyline."""
    P = tools.v[verts]
    s = _arc(P)
    s = s / s[-1]
    out = []
    for f in fractions:
        k = int(np.clip(np.searchsorted(s, f, side="right") - 1, 0, len(verts) - 2))
        t = (f - s[k]) / max(s[k + 1] - s[k], 1e-12)
        a, b = verts[k], verts[k + 1]
        t = float(np.clip(t, 0, 1))
        try:
            out.append(tools.on_edge(a, b, t))
        except ValueError:  # not a mesh edge (a silhouette polyline): nearer vertex
            out.append(tools.at_vertex(a if t < 0.5 else b))
    return out


def _opening_arcs(tools: SurfaceTools, loop: list[int]) -> tuple[int, int, list[int], list[int]]:
    """Split an opening loop at its x-extreme vertices: (min-x, max-x, upper arc, lower arc).

    Both arcs run from the min-x corner to the max-x corner.
    """
    xs = tools.v[loop, 0]
    i0, i1 = int(np.argmin(xs)), int(np.argmax(xs))
    n = len(loop)
    path_a = [loop[(i0 + k) % n] for k in range((i1 - i0) % n + 1)]
    path_b = [loop[(i0 - k) % n] for k in range((i0 - i1) % n + 1)]
    ya, yb = tools.v[path_a, 1].mean(), tools.v[path_b, 1].mean()
    upper, lower = (path_a, path_b) if ya > yb else (path_b, path_a)
    return loop[i0], loop[i1], upper, lower


def _vertex_mask_values(
    data_uv: np.ndarray,
    faces_uv: np.ndarray,
    faces: np.ndarray,
    mask: np.ndarray,
    num_vertices: int,
) -> np.ndarray:
    """Per-vertex value (0..1) of a UV mask image (v up), averaged over the vertex's corners."""
    H, W = mask.shape
    acc = np.zeros(num_vertices)
    cnt = np.zeros(num_vertices)
    uv = data_uv[faces_uv.reshape(-1)]
    col = np.clip(np.round(uv[:, 0] * W).astype(int), 0, W - 1)
    row = np.clip(np.round((1 - uv[:, 1]) * H).astype(int), 0, H - 1)
    vals = mask[row, col] / 255.0
    np.add.at(acc, faces.reshape(-1), vals)
    np.add.at(cnt, faces.reshape(-1), 1)
    return acc / np.maximum(cnt, 1)


#: subject's-right landmark -> its mirror image on the subject's left (iBUG numbering)
MIRROR_PAIRS: dict[int, int] = {
    **{k: 16 - k for k in range(8)},
    **{17 + k: 26 - k for k in range(5)},
    31: 35,
    32: 34,
    36: 45,
    37: 44,
    38: 43,
    39: 42,
    41: 46,
    40: 47,
    48: 54,
    49: 53,
    50: 52,
    59: 55,
    58: 56,
    60: 64,
    61: 63,
    67: 65,
}


def choose_landmarks(tools: SurfaceTools, info: dict[str, Any]) -> list[Point]:
    """The 68 landmarks (see the module docstring) on the template.

    Also leaves the curves it traced in ``info["curves"]`` (vertex polylines)
    for the keypoint regions.
    """
    v = tools.v
    loops = boundary_loops(tools.f[tools.skin])
    centres = {k: np.asarray(c) for k, c in info["centres"].items()}

    def loop_near(point: np.ndarray) -> list[int]:
        return min(loops, key=lambda lp: np.linalg.norm(v[lp].mean(0) - point))

    curves = info.setdefault("curves", {})
    L: dict[int, Point] = {}
    right_eye = loop_near(centres["right_eye"])
    left_eye = loop_near(centres["right_eye"] * np.array([-1.0, 1.0, 1.0]))
    points, eye, eye_y = _eye_landmarks(tools, right_eye, left_eye, curves)
    L.update(points)
    points, y_mouth = _inner_lip_landmarks(tools, loop_near(centres["mouth"]), curves)
    L.update(points)
    points, half = _outer_lip_landmarks(tools, info["lips_vertices"], y_mouth)
    L.update(points)
    y_upper_lip = tools.position(L[51])[1]
    points, nose = _nose_landmarks(tools, eye["top_y"], y_upper_lip, eye["inner_x"])
    L.update(points)
    L.update(_brow_landmarks(tools, eye))
    L.update(_contour_landmarks(tools, info, eye_y, y_mouth, curves))
    # the subject's-right points mirrored onto the left
    for right, left in MIRROR_PAIRS.items():
        if left not in L:
            L[left] = tools.mirrored(L[right])
    info["lip_half_width"] = half
    info["mouth_y"] = y_mouth
    info["nose"] = nose
    info["eye"] = eye
    missing = sorted(set(range(68)) - set(L))
    if missing:
        raise RuntimeError(f"landmarks not placed: {missing}")
    return [L[i] for i in range(68)]


def _eye_landmarks(
    tools: SurfaceTools, right_loop: list[int], left_loop: list[int], curves: dict[str, Any]
) -> tuple[dict[int, Point], dict[str, Any], float]:
    """Right eye (x < 0): 36 outer (min x), 37, 38 upper, 39 inner, 40, 41 lower.

    Returns the points, the eye's ``outer_x``, ``inner_x`` and ``top_y``, and the
    height of the outer corner; both lids' curves go to ``curves``.
    """
    v = tools.v
    c0, c1, up, low = _opening_arcs(tools, right_loop)
    L: dict[int, Point] = {}
    L[36], L[39] = tools.at_vertex(c0), tools.at_vertex(c1)
    L[37], L[38] = _sample_polyline(tools, up, np.array([1 / 3, 2 / 3]))
    L[41], L[40] = _sample_polyline(tools, low, np.array([1 / 3, 2 / 3]))
    curves["right_eye_top"], curves["right_eye_bottom"] = up, low
    _, _, lup, llow = _opening_arcs(tools, left_loop)
    curves["left_eye_top"], curves["left_eye_bottom"] = lup, llow
    eye = {"outer_x": v[c0, 0], "inner_x": v[c1, 0], "top_y": v[up, 1].max()}
    return L, eye, v[c0, 1]


def _inner_lip_landmarks(
    tools: SurfaceTools, mouth_loop: list[int], curves: dict[str, Any]
) -> tuple[dict[int, Point], float]:
    """Mouth opening: 60 (min x), 61-63 upper inner, 64 (max x), 65-67 lower inner.

    Returns the points and the height of the mouth corners.
    """
    v = tools.v
    m0, m1, mup, mlow = _opening_arcs(tools, mouth_loop)
    L: dict[int, Point] = {}
    L[60], L[64] = tools.at_vertex(m0), tools.at_vertex(m1)
    L[61], L[62], L[63] = _sample_polyline(tools, mup, np.array([0.25, 0.5, 0.75]))
    L[67], L[66], L[65] = _sample_polyline(tools, mlow, np.array([0.25, 0.5, 0.75]))
    curves["upper_lip_in"], curves["lower_lip_in"] = mup, mlow
    return L, 0.5 * (v[m0, 1] + v[m1, 1])


def _outer_lip_landmarks(
    tools: SurfaceTools, lips: np.ndarray, y_mouth: float
) -> tuple[dict[int, Point], float]:
    """Outer lips 48-51, 57-59 from the lips mask: the border of the region with
    mask > 0.5. Returns the points and the lips' half-width."""
    v = tools.v
    corner_r = lips[np.argmin(v[lips, 0])]
    L: dict[int, Point] = {48: tools.at_vertex(int(corner_r))}
    half = -v[corner_r, 0]
    for idx, fx, upper in (
        (49, -0.62, True),
        (50, -0.28, True),
        (51, 0.0, True),
        (59, -0.62, False),
        (58, -0.28, False),
        (57, 0.0, False),
    ):
        x = fx * half
        band = lips[np.abs(v[lips, 0] - x) < 0.0025]
        side = band[v[band, 1] > y_mouth] if upper else band[v[band, 1] < y_mouth]
        yb = v[side, 1].max() if upper else v[side, 1].min()
        L[idx] = tools.ray_front(x, yb)
    return L, half


def _nose_landmarks(
    tools: SurfaceTools, y_nasion: float, y_upper_lip: float, eye_inner_x: float
) -> tuple[dict[int, Point], dict[str, Any]]:
    """Nose 27-33 from the midline profile, nasion to upper lip; returns the points
    and the heights and alar half-width found."""
    ys = np.linspace(y_nasion, y_upper_lip, 200)
    profile = [tools.ray_front(0.0, y) for y in ys]
    zs = np.array([tools.position(p)[2] for p in profile])
    tip = int(np.argmax(zs))
    L: dict[int, Point] = {27: profile[0], 30: profile[tip]}
    y_tip = ys[tip]
    L[28] = tools.ray_front(0.0, y_nasion + (y_tip - y_nasion) / 3)
    L[29] = tools.ray_front(0.0, y_nasion + 2 * (y_tip - y_nasion) / 3)
    below = np.arange(tip, len(ys))
    # subnasale: the deepest point of the profile between the tip and the upper lip
    sub = int(below[np.argmin(zs[below])]) if len(below) > 1 else tip
    y_sub = ys[sub]
    L[33] = profile[sub]
    alar = 0.5 * abs(eye_inner_x) * 2 * 0.5  # alar half-width ~ half the intercanthal width
    L[31] = tools.ray_front(-alar, y_sub + 0.25 * (y_tip - y_sub))
    L[32] = tools.ray_front(-0.5 * alar, y_sub + 0.08 * (y_tip - y_sub))
    nose = {
        "y_nasion": y_nasion,
        "y_tip": y_tip,
        "y_sub": y_sub,
        "alar": alar,
        "y_upper_lip": y_upper_lip,
    }
    return L, nose


def _brow_landmarks(tools: SurfaceTools, eye: dict[str, Any]) -> dict[int, Point]:
    """Right brow: 17 (lateral) .. 21 (medial), an arch above the eye."""
    eye_outer_x, eye_inner_x, eye_top_y = eye["outer_x"], eye["inner_x"], eye["top_y"]
    eye_w = eye_inner_x - eye_outer_x
    L: dict[int, Point] = {}
    for k, t in enumerate(np.linspace(0.0, 1.0, 5)):
        x = eye_outer_x - 0.15 * eye_w + t * (1.1 * eye_w)
        lift = 0.50 * eye_w * (0.80 + 0.25 * np.sin(np.pi * (0.15 + 0.75 * (1 - t))))
        L[17 + k] = tools.ray_front(x, eye_top_y + lift)
    return L


def _contour_landmarks(
    tools: SurfaceTools,
    info: dict[str, Any],
    eye_y: float,
    mouth_y: float,
    curves: dict[str, Any],
) -> dict[int, Point]:
    """Jaw contour, right half 0..8, evenly along the frontal silhouette; both
    halves' curves go to ``curves``."""
    contour = frontal_silhouette(tools, info, eye_y=eye_y, mouth_y=mouth_y)
    curves["right_contour"] = contour
    curves["left_contour"] = [int(tools.mirror[i]) for i in contour]
    points = _sample_polyline(tools, contour, np.linspace(0.0, 1.0, 9))
    return dict(enumerate(points))


def frontal_silhouette(
    tools: SurfaceTools, info: dict[str, Any], eye_y: float, mouth_y: float
) -> list[int]:
    """Right half of the face's frontal outline, from eye height down to the chin (x = 0).

    Candidates are the skin vertices of the MPFB face region (which stops at
    the jaw line and in front of the ears). For each direction around a centre
    between the eyes and the mouth, the farthest candidate in the frontal
    projection is taken.
    """
    v = tools.v
    cand = info["contour_candidates"]
    c = np.array([0.0, 0.5 * (eye_y + mouth_y)])
    d = v[cand, :2] - c
    ang = np.arctan2(d[:, 1], d[:, 0])
    r = np.linalg.norm(d, axis=1)
    # start direction: the silhouette at eye height on the right side
    band = cand[np.abs(v[cand, 1] - eye_y) < 0.004]
    start = band[np.argmin(v[band, 0])]
    a0 = np.arctan2(v[start, 1] - c[1], v[start, 0] - c[0])  # near pi
    if a0 < 0:
        a0 += 2 * np.pi
    angles = np.linspace(a0, 1.5 * np.pi, 60)
    out: list[int] = []
    angw = np.mod(ang, 2 * np.pi)
    for a in angles:
        sel = np.abs(angw - a) < np.radians(2.0)
        if not sel.any():
            continue
        k = int(np.argmax(np.where(sel, r, -1)))
        vi = int(cand[k])
        if not out or out[-1] != vi:
            out.append(vi)
    # end exactly on a midline vertex below the chin
    return out


def add_topology(
    data: HeadModelData,
    src: Any,
    labels: dict[str, np.ndarray],
    extras: dict[str, np.ndarray],
    metadata: dict[str, Any],
) -> HeadModelData:
    """Choose landmarks, vertex sets, regions and appearance; store them as extras."""
    v = data.v_template
    V = len(v)
    skin_faces = np.nonzero(src.face_labels["head"])[0]
    # anny's default head is symmetric: it fixes the left/right vertex pairing
    reference = src.neutral_vertices @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T
    tools = SurfaceTools(v, data.faces, skin_faces, mirror_reference=reference)
    masks = {
        name: _vertex_mask_values(src.uv, src.faces_uv, src.faces, img, V)
        for name, img in src.masks.items()
    }
    skin = labels["head"]
    eyes = {
        "left": np.union1d(labels["eye_front.L"], labels["eye_back.L"]),
        "right": np.union1d(labels["eye_front.R"], labels["eye_back.R"]),
    }
    neck = data.lbs_weights[:, 0] > NECK_WEIGHT
    lips = skin[masks["lips"][skin] > 0.5]
    head_set = skin[~neck[skin]]
    # the jaw contour is the frontal outline of the MPFB face region (no ears, no neck)
    cand = head_set[(masks["face"][head_set] > 0.5) & (masks["ears"][head_set] < 0.2)]
    info = {
        "centres": {
            "right_eye": v[eyes["right"]].mean(0),
            "mouth": v[labels["mouth_cavity"]].mean(0),
        },
        "lips_vertices": lips,
        "contour_candidates": cand,
    }
    lmk = choose_landmarks(tools, info)
    emb = LandmarkEmbedding(
        face_index=np.array([p[0] for p in lmk], np.int64),
        barycentric=np.array([p[1] for p in lmk]),
    )
    face_set = head_set[(masks["face"][head_set] > 0.5) & (masks["ears"][head_set] < 0.2)]
    vertex_sets = {
        "head": head_set,
        "face": face_set,
        "skin": skin,
        "eyeballs": np.union1d(eyes["left"], eyes["right"]),
        "left_eyeball": eyes["left"],
        "right_eyeball": eyes["right"],
        "mouth_cavity": np.union1d(labels["mouth_cavity"], labels["tongue"]),
        "eye_cavities": np.union1d(labels["eye_cavity.L"], labels["eye_cavity.R"]),
        "neck": skin[neck[skin]],
        "lips": lips,
    }
    regions = keypoint_regions_191(tools, lmk, info, head_set)
    assets = HeadAssets(
        num_vertices=V,
        faces=data.faces,
        vertex_sets=vertex_sets,
        landmarks_68=emb,
        keypoints_191=np.concatenate(list(regions.values())),
        regions_191=regions,
    )
    extras = dict(extras)
    extras.update(assets_to_extras(assets))
    extras["uv"] = src.uv.astype(np.float32)
    extras["faces_uv"] = src.faces_uv.astype(np.int32)
    for name in ("lips", "eyelids", "face", "ears"):
        extras[f"appearance:{name}"] = masks[name].astype(np.float32)
    positions = np.stack([tools.position(p) for p in lmk])
    metadata = dict(metadata)
    metadata["landmarks"] = {
        "outer_eye_corner_distance_m": float(np.linalg.norm(positions[36] - positions[45])),
        "inner_eye_corner_distance_m": float(np.linalg.norm(positions[39] - positions[42])),
    }
    return replace(data, extras=extras, metadata=metadata)


#: the authors' 191-keypoint regions (file, region, count), in their order
REGIONS_191 = (
    ("brows", "left_brow_bottom", 8),
    ("brows", "left_brow_top", 8),
    ("brows", "right_brow_bottom", 8),
    ("brows", "right_brow_top", 8),
    ("contour", "left_contour", 13),
    ("contour", "right_contour", 13),
    ("eyes", "left_eye_bottom", 11),
    ("eyes", "left_eye_top", 11),
    ("eyes", "right_eye_bottom", 11),
    ("eyes", "right_eye_top", 11),
    ("forehead", "forehead", 7),
    ("lips", "lower_lip_in", 11),
    ("lips", "lower_lip_out", 13),
    ("lips", "upper_lip_in", 11),
    ("lips", "upper_lip_out", 15),
    ("nose", "nose_front_bridge", 8),
    ("nose", "nose_left_bridge", 6),
    ("nose", "nose_left_wing", 5),
    ("nose", "nose_philtrum", 2),
    ("nose", "nose_right_bridge", 6),
    ("nose", "nose_right_wing", 5),
)


def keypoint_regions_191(
    tools: SurfaceTools, lmk: list[Point], info: dict[str, Any], skin: np.ndarray
) -> dict[str, np.ndarray]:
    """Analogues of the authors' 191 keypoints on this mesh ("left" = subject's left, +x).

    Each region is a curve on the template sampled evenly and snapped to the
    nearest skin vertex.
    """
    P = np.stack([tools.position(p) for p in lmk])
    curves = info["curves"]

    def snap(points: np.ndarray) -> np.ndarray:
        return np.array([tools.closest_vertex(p, skin) for p in points], np.int64)

    def along(verts: list[int], n: int) -> np.ndarray:
        pts = np.stack(
            [tools.position(p) for p in _sample_polyline(tools, verts, np.linspace(0, 1, n))]
        )
        return snap(pts)

    def front(xy: np.ndarray) -> np.ndarray:
        return snap(np.stack([tools.position(tools.ray_front(x, y)) for x, y in xy]))

    def polyline(points: np.ndarray, n: int) -> np.ndarray:
        s = _arc(points)
        s = s / s[-1]
        t = np.linspace(0, 1, n)
        return np.stack([np.interp(t, s, points[:, k]) for k in range(3)], axis=1)

    out: dict[str, np.ndarray] = {}
    for side, idx in (("right", list(range(17, 22))), ("left", list(range(22, 27)))):
        brow = P[idx]
        for name, dy in (("bottom", -0.003), ("top", 0.003)):
            pts = polyline(brow, 8)
            out[f"brows/{side}_brow_{name}"] = front(pts[:, :2] + [0.0, dy])
    out["contour/left_contour"] = along(curves["left_contour"], 13)
    out["contour/right_contour"] = along(curves["right_contour"], 13)
    for side in ("left", "right"):
        for part in ("bottom", "top"):
            out[f"eyes/{side}_eye_{part}"] = along(curves[f"{side}_eye_{part}"], 11)
    brow_y = P[17:27, 1].mean()
    xs = np.linspace(-0.045, 0.045, 7)
    out["forehead/forehead"] = front(np.stack([xs, np.full(7, brow_y + 0.03)], 1))
    out["lips/lower_lip_in"] = along(curves["lower_lip_in"], 11)
    out["lips/lower_lip_out"] = snap(polyline(P[[54, 55, 56, 57, 58, 59, 48]], 13))
    out["lips/upper_lip_in"] = along(curves["upper_lip_in"], 11)
    out["lips/upper_lip_out"] = snap(polyline(P[[48, 49, 50, 51, 52, 53, 54]], 15))
    nose = info["nose"]
    ys = np.linspace(nose["y_nasion"], nose["y_tip"], 8)
    out["nose/nose_front_bridge"] = front(np.stack([np.zeros(8), ys], 1))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        ys6 = np.linspace(nose["y_nasion"] - 0.008, nose["y_tip"] + 0.004, 6)
        xs6 = sign * np.linspace(0.006, 0.010, 6)
        out[f"nose/nose_{side}_bridge"] = front(np.stack([xs6, ys6], 1))
        ang = np.linspace(0.2, 1.4, 5)
        cx, cy = sign * nose["alar"] * 0.8, nose["y_sub"] + 0.45 * (nose["y_tip"] - nose["y_sub"])
        r = 0.6 * nose["alar"]
        out[f"nose/nose_{side}_wing"] = front(
            np.stack([cx + sign * r * np.sin(ang), cy + r * np.cos(ang) - 0.3 * r], 1)
        )
    yp = np.linspace(nose["y_sub"], nose["y_upper_lip"], 4)[1:3]
    out["nose/nose_philtrum"] = front(np.stack([np.zeros(2), yp], 1))
    ordered = {f"{f}/{r}": out[f"{f}/{r}"] for f, r, _ in REGIONS_191}
    for (f, r, n), arr in zip(REGIONS_191, ordered.values(), strict=True):
        if len(arr) != n:
            raise RuntimeError(f"region {f}/{r}: {len(arr)} points, expected {n}")
    return ordered
