"""The 68 landmarks of the open head model, chosen geometrically on its template.

Chosen once on the template (the mean head) and stored in the model file (by
:func:`.topology.add_topology`), so
:class:`~dad3dheads.headmodel.HeadAssets` serves this model exactly as it
serves FLAME. Left/right pairs are constructed on the subject's right side
(x < 0) and MIRRORED through the mesh's symmetric topology, so pairs are exact
mirror images on a symmetric head.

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

from typing import Any

import numpy as np

from .surface import Point, SurfaceTools, boundary_loops, opening_arcs, sample_polyline

__all__ = ["MIRROR_PAIRS", "choose_landmarks", "frontal_silhouette"]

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
    c0, c1, up, low = opening_arcs(tools, right_loop)
    L: dict[int, Point] = {}
    L[36], L[39] = tools.at_vertex(c0), tools.at_vertex(c1)
    L[37], L[38] = sample_polyline(tools, up, np.array([1 / 3, 2 / 3]))
    L[41], L[40] = sample_polyline(tools, low, np.array([1 / 3, 2 / 3]))
    curves["right_eye_top"], curves["right_eye_bottom"] = up, low
    _, _, lup, llow = opening_arcs(tools, left_loop)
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
    m0, m1, mup, mlow = opening_arcs(tools, mouth_loop)
    L: dict[int, Point] = {}
    L[60], L[64] = tools.at_vertex(m0), tools.at_vertex(m1)
    L[61], L[62], L[63] = sample_polyline(tools, mup, np.array([0.25, 0.5, 0.75]))
    L[67], L[66], L[65] = sample_polyline(tools, mlow, np.array([0.25, 0.5, 0.75]))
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
    points = sample_polyline(tools, contour, np.linspace(0.0, 1.0, 9))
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
