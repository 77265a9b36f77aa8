"""What a portrait has besides a bald head: hair, beard, neck and shoulders, glasses, hats, masks.

Every part is a triangle mesh with per-vertex colours in the head model's
space (metres, y up, face toward +z; ``docs/conventions.md`` §1), built from
the POSED head (after expression and jaw), so ``compose`` transforms it with
the head's model-view matrix and renders it with the head in one pass. None
of it changes the annotation: the ground truth stays the head model's
vertices, and what these parts hide of the face counts toward the
``occlusions`` attribute (measured after rendering).

Parts (each drawn by :func:`sample_dressing` from the scene's generator):

* **hair**: a shell over the scalp (skin vertices above a hairline that runs
  from the forehead over the ears to the nape; its height, the shell's
  thickness and waviness vary by style), vertex colours with strand-like
  streaks; long styles add a curtain behind the head down to the shoulders,
  bangs lower the front hairline; "none" is bald;
* **beard**: a thin shell over the lower face and jaw, or stubble as a
  darker skin tint;
* **body**: a neck that bends from the head's rotation to the body's (the body
  turns with a share of the head's yaw), and shoulders as a rounded block with
  clothing colours and a collar;
* **glasses** (frames as tubes around the eyes with a bridge and temples;
  sunglasses with opaque lenses), **hats** (a cap shell, with a brim for a
  baseball cap), **face masks** (a shell over nose, mouth and chin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["DressingModel", "MeshPart", "build_dressing", "sample_dressing"]

HAIR_COLORS = np.array(
    [
        [0.05, 0.04, 0.035],  # black
        [0.14, 0.09, 0.06],  # dark brown
        [0.30, 0.19, 0.11],  # brown
        [0.52, 0.36, 0.20],  # light brown
        [0.75, 0.60, 0.36],  # blond
        [0.45, 0.18, 0.08],  # auburn
        [0.55, 0.55, 0.55],  # grey
        [0.85, 0.85, 0.83],  # white
    ]
)
CLOTH_COLORS = np.array(
    [
        [0.08, 0.08, 0.1],
        [0.9, 0.9, 0.88],
        [0.15, 0.2, 0.45],
        [0.5, 0.1, 0.1],
        [0.3, 0.35, 0.25],
        [0.55, 0.5, 0.45],
        [0.7, 0.55, 0.2],
        [0.35, 0.2, 0.4],
    ]
)
HAIR_STYLES = ("none", "buzz", "short", "medium", "long", "bangs", "bun")
_STYLE_P = (0.1, 0.12, 0.3, 0.18, 0.18, 0.07, 0.05)


@dataclass
class MeshPart:
    """``vertices (N, 3)`` model space, ``faces (F, 3)``, ``colors (N, 3)`` in [0, 1]."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray


@dataclass
class DressingModel:
    """What the builders need of the head model (computed once per worker)."""

    faces: np.ndarray  # (F, 3) the head's triangles
    skin: np.ndarray  # bool (V,): skin vertices
    ears: np.ndarray  # float (V,): ear mask
    lips: np.ndarray  # float (V,)
    centre: np.ndarray  # (3,) the skull centre
    neck_ring: tuple[np.ndarray, float, float, float]  # centre xz, rx, rz, bottom y
    brow_distance: np.ndarray  # (V,) metres from the brow line
    landmark_index: np.ndarray  # (68, 3) vertex indices
    landmark_weight: np.ndarray  # (68, 3) barycentric weights

    @classmethod
    def from_head_model(cls, data: Any, assets: Any) -> DressingModel:
        from ..openhead.appearance import brow_distance

        V = data.num_vertices
        skin = np.zeros(V, bool)
        skin[np.asarray(data.extras.get("vertex_set:skin", np.arange(V)))] = True
        ears = np.asarray(data.extras.get("appearance:ears", np.zeros(V)), np.float64)
        lips = np.asarray(data.extras.get("appearance:lips", np.zeros(V)), np.float64)
        v = data.v_template
        neck = np.asarray(data.extras.get("vertex_set:neck", np.arange(V)))
        nv = v[neck]
        bottom = float(nv[:, 1].min())
        ring = nv[nv[:, 1] < bottom + 0.01]
        centre_xz = ring[:, [0, 2]].mean(0)
        rx = float(np.abs(ring[:, 0] - centre_xz[0]).max())
        rz = float(np.abs(ring[:, 2] - centre_xz[1]).max())
        idx, w = assets.landmarks_68.vertex_weights(np.asarray(assets.faces))
        lo, hi = v[skin].min(0), v[skin].max(0)
        return cls(
            faces=np.asarray(data.faces),
            skin=skin,
            ears=ears,
            lips=lips,
            centre=np.array([0.0, 0.0, (lo[2] + hi[2]) / 2]),
            neck_ring=(centre_xz, rx, rz, bottom),
            brow_distance=brow_distance(data),
            landmark_index=np.asarray(idx),
            landmark_weight=np.asarray(w),
        )

    def landmarks(self, vertices: np.ndarray) -> np.ndarray:
        return (vertices[self.landmark_index] * self.landmark_weight[..., None]).sum(1)


# ----------------------------------------------------------------- sampling
def sample_dressing(rng: np.random.Generator, gender: str, age: str | None) -> dict[str, Any]:
    """Random parts of one portrait (plain data, reproducible from ``rng``)."""
    style = str(rng.choice(HAIR_STYLES, p=_STYLE_P))
    if gender == "male" and style in ("long", "bun") and rng.uniform() < 0.6:
        style = "short"
    if age == "senior" and rng.uniform() < 0.5:
        hair_color = HAIR_COLORS[int(rng.integers(6, 8))]
    else:
        hair_color = HAIR_COLORS[
            int(rng.choice(8, p=[0.25, 0.25, 0.17, 0.1, 0.1, 0.06, 0.04, 0.03]))
        ]
    out: dict[str, Any] = {
        "hair": {
            "style": style,
            "color": np.clip(hair_color * rng.uniform(0.85, 1.15, 3), 0, 1),
            "front": float(rng.uniform(0.62, 0.95)),
            "side": float(rng.uniform(0.05, 0.35)),
            "back": float(rng.uniform(-0.75, -0.25)),
            "thickness": float(rng.uniform(0.004, 0.012)),
            "volume": float(rng.uniform(0.008, 0.03)),
            "length": float(rng.uniform(0.06, 0.28)),
            "wave_seed": int(rng.integers(1 << 31)),
        },
        "brow": {
            "width": float(rng.uniform(0.003, 0.008)),
            "darkness": float(rng.uniform(0.4, 0.9)),
        },
        "beard": None,
        "body": {
            "yaw_share": float(rng.uniform(0.2, 0.8)),
            "yaw_jitter": float(rng.normal(0, 8)),
            "pitch": float(rng.normal(0, 6)),
            "roll": float(rng.normal(0, 4)),
            "neck_length": float(rng.uniform(0.05, 0.09)),
            "neck_scale": float(rng.uniform(0.9, 1.15)),
            "shoulder_width": float(rng.uniform(0.17, 0.23)),
            "color": CLOTH_COLORS[int(rng.integers(len(CLOTH_COLORS)))] * rng.uniform(0.8, 1.1, 3),
            "pattern": str(rng.choice(["plain", "stripes", "noise"], p=[0.6, 0.2, 0.2])),
            "pattern_seed": int(rng.integers(1 << 31)),
            "turtleneck": bool(rng.uniform() < 0.1),
        },
        "glasses": None,
        "hat": None,
        "mask": None,
        "skin_seed": int(rng.integers(1 << 31)),
        "freckles": float(rng.uniform(0, 1) ** 3),
        "makeup": bool(gender == "female" and rng.uniform() < 0.4),
        "lip_color": rng.uniform([0.55, 0.1, 0.15], [0.85, 0.35, 0.4]),
    }
    if gender == "male" and age not in ("child",) and rng.uniform() < 0.35:
        out["beard"] = {
            "kind": str(
                rng.choice(["stubble", "short", "full", "goatee"], p=[0.4, 0.25, 0.2, 0.15])
            ),
            "thickness": float(rng.uniform(0.003, 0.014)),
        }
    if rng.uniform() < 0.22:
        out["glasses"] = {
            "sun": bool(rng.uniform() < 0.25),
            "width": float(rng.uniform(1.25, 1.6)),
            "height": float(rng.uniform(0.55, 0.85)),
            "tube": float(rng.uniform(0.0012, 0.0028)),
            "color": rng.uniform(0.0, 0.6, 3) * (1 if rng.uniform() < 0.5 else 0.2),
            "forward": float(rng.uniform(0.012, 0.018)),
        }
    if rng.uniform() < 0.1:
        out["hat"] = {
            "kind": str(rng.choice(["cap", "beanie"])),
            "color": CLOTH_COLORS[int(rng.integers(len(CLOTH_COLORS)))],
            "depth": float(rng.uniform(0.35, 0.6)),
        }
    if rng.uniform() < 0.06:
        out["mask"] = {
            "color": np.array(
                [[0.6, 0.75, 0.9], [0.95, 0.95, 0.95], [0.1, 0.1, 0.12], [0.3, 0.45, 0.6]]
            )[int(rng.integers(4))],
            "top": float(rng.uniform(0.35, 0.65)),
        }
    return out


# ------------------------------------------------------------------ helpers
def _normals(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    from ..render import vertex_normals

    return vertex_normals(v, faces)


def _smooth_field(points: np.ndarray, seed: int, scale: float, octaves: int = 3) -> np.ndarray:
    """A smooth random field in [-1, 1] at ``points`` (sums of random sinusoids)."""
    rng = np.random.default_rng(seed)
    out = np.zeros(len(points))
    for o in range(octaves):
        k = rng.normal(size=(4, 3)) * scale * (2**o)
        ph = rng.uniform(0, 2 * math.pi, 4)
        out += np.sin(points @ k.T + ph).mean(1) / (2**o)
    return out / max(np.abs(out).max(), 1e-9)


def _sub_mesh(faces: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Faces whose three vertices are kept, renumbered; and the kept vertex ids in order."""
    tri = faces[keep[faces].all(1)]
    ids = np.unique(tri)
    remap = np.full(len(keep), -1)
    remap[ids] = np.arange(len(ids))
    return remap[tri], ids


def _shell(
    v: np.ndarray,
    faces: np.ndarray,
    keep: np.ndarray,
    thickness: np.ndarray,
    normals: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A copy of the kept region pushed out along the normals by ``thickness`` (per vertex)."""
    tri, ids = _sub_mesh(faces, keep)
    return v[ids] + normals[ids] * thickness[ids, None], tri, ids


def _spherical(v: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = v - centre
    r = np.linalg.norm(d, axis=1).clip(1e-9)
    return np.arcsin(np.clip(d[:, 1] / r, -1, 1)), np.arctan2(d[:, 0], d[:, 2])


def _hairline(az: np.ndarray, front: float, side: float, back: float) -> np.ndarray:
    """Elevation of the hairline at azimuth ``az`` (0: front, +-pi: back)."""
    a = np.abs(az) / (math.pi / 2)
    return np.where(a < 1, front + (side - front) * a, side + (back - side) * (a - 1))


def _tube(path: np.ndarray, radius: float, sides: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """A tube (open ends) of ``radius`` along the ``(N, 3)`` polyline."""
    n = len(path)
    tang = np.gradient(path, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True).clip(1e-12)
    ref = np.where(np.abs(tang[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    a = np.cross(tang, ref)
    a /= np.linalg.norm(a, axis=1, keepdims=True).clip(1e-12)
    b = np.cross(tang, a)
    ang = np.linspace(0, 2 * math.pi, sides, endpoint=False)
    ring = np.cos(ang)[None, :, None] * a[:, None] + np.sin(ang)[None, :, None] * b[:, None]
    verts = (path[:, None] + radius * ring).reshape(-1, 3)
    faces = []
    for i in range(n - 1):
        for j in range(sides):
            p, q = i * sides + j, i * sides + (j + 1) % sides
            faces += [[p, q, q + sides], [p, q + sides, p + sides]]
    return verts, np.array(faces, np.int64).reshape(-1, 3)


def _grid_faces(rows: int, cols: int) -> np.ndarray:
    f = []
    for i in range(rows - 1):
        for j in range(cols - 1):
            p = i * cols + j
            f += [[p, p + cols, p + 1], [p + 1, p + cols, p + cols + 1]]
    return np.array(f, np.int64).reshape(-1, 3)


def _rotation(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    Ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    Rz = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return Ry @ Rx @ Rz


def _axis_angle(R: np.ndarray) -> np.ndarray:
    c = np.clip((np.trace(R) - 1) / 2, -1, 1)
    theta = math.acos(c)
    if theta < 1e-9:
        return np.zeros(3)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * math.sin(theta))
    return w * theta


def _rodrigues(w: np.ndarray) -> np.ndarray:
    t = float(np.linalg.norm(w))
    if t < 1e-12:
        return np.eye(3)
    k = w / t
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


# ------------------------------------------------------------------ builders
def _hair(
    m: DressingModel, v: np.ndarray, n: np.ndarray, spec: dict[str, Any], hat: Any
) -> list[MeshPart]:
    style = spec["style"]
    if style == "none":
        return []
    el, az = _spherical(v, m.centre)
    front, side, back = spec["front"], spec["side"], spec["back"]
    if style == "bangs":
        front = min(front, 0.42)
    if style == "buzz":
        front, side = max(front, 0.75), max(side, 0.2)
    wave = _smooth_field(v, spec["wave_seed"], 40.0)
    line = _hairline(az, front, side, back) + 0.05 * wave
    ears = m.ears > 0.3
    scalp = m.skin & (el > line) & ~ears
    if style in ("long", "medium", "bun"):
        scalp |= m.skin & ears & (el > line - 0.2)
    if not scalp.any():
        return []
    depth = el - line
    thick = (
        spec["thickness"]
        if style == "buzz"
        else spec["thickness"] + spec["volume"] * (0.7 + 0.3 * wave)
    )
    taper = np.clip(depth / 0.18, 0.05, 1.0)
    t = thick * taper
    verts, tri, ids = _shell(v, m.faces, scalp, t, n)
    col = _hair_colors(spec["color"], verts, az[ids], spec["wave_seed"])
    parts = [MeshPart("hair", verts, tri, col)]
    if style in ("long", "medium") and hat is None:
        parts.append(_hair_curtain(m, v, spec, long=style == "long"))
    if style == "bun":
        parts.append(_bun(m, v, spec))
    return parts


def _hair_colors(base: np.ndarray, pts: np.ndarray, az: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed + 1)
    phase = rng.uniform(0, 2 * math.pi, 3)
    streak = (
        np.sin(az * 37 + phase[0]) * 0.5
        + np.sin(az * 91 + phase[1]) * 0.3
        + np.sin(az * 173 + phase[2]) * 0.2
    )
    shade = 1.0 + 0.25 * streak + 0.15 * _smooth_field(pts, seed + 2, 60.0)
    return np.clip(base[None] * shade[:, None], 0, 1)


def _hair_curtain(m: DressingModel, v: np.ndarray, spec: dict[str, Any], long: bool) -> MeshPart:
    """Hair hanging behind and beside the head: an open surface of revolution."""
    c = m.centre
    skin = v[m.skin]
    top = c[1] + 0.02
    bottom = m.neck_ring[3] - (spec["length"] if long else 0.3 * spec["length"])
    rows, cols = 14, 28
    az0 = math.radians(100 if long else 115)
    az = np.linspace(az0, 2 * math.pi - az0, cols)
    ys = np.linspace(top, bottom, rows)
    # the head's horizontal radius near ear level, per direction
    band = skin[np.abs(skin[:, 1] - c[1]) < 0.03]
    d = band[:, [0, 2]] - c[[0, 2]]
    ang = np.arctan2(d[:, 0], d[:, 1])
    rad = np.linalg.norm(d, axis=1)
    r0 = np.array(
        [
            rad[np.abs(((ang - a + math.pi) % (2 * math.pi)) - math.pi) < 0.2].max(initial=0.09)
            for a in az
        ]
    )
    pts = []
    for i, y in enumerate(ys):
        s = i / (rows - 1)
        r = r0 + spec["volume"] + 0.01 + 0.03 * s
        pts.append(np.stack([c[0] + r * np.sin(az), np.full(cols, y), c[2] + r * np.cos(az)], 1))
    verts = np.concatenate(pts)
    wave = _smooth_field(verts, spec["wave_seed"] + 3, 30.0)
    verts[:, [0, 2]] += (verts[:, [0, 2]] - c[[0, 2]]) * 0.08 * wave[:, None]
    azv = np.tile(az, rows)
    return MeshPart(
        "hair",
        verts,
        _grid_faces(rows, cols),
        _hair_colors(spec["color"], verts, azv, spec["wave_seed"]),
    )


def _sphere(
    centre: np.ndarray, radii: np.ndarray, rows: int = 10, cols: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    th = np.linspace(0, math.pi, rows)
    ph = np.linspace(0, 2 * math.pi, cols)
    T, P = np.meshgrid(th, ph, indexing="ij")
    pts = np.stack([np.sin(T) * np.cos(P), np.cos(T), np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    return centre + pts * radii, _grid_faces(rows, cols)


def _bun(m: DressingModel, v: np.ndarray, spec: dict[str, Any]) -> MeshPart:
    top = v[m.skin][np.argmax(v[m.skin, 1])]
    centre = top + np.array([0.0, 0.005, -0.06])
    verts, faces = _sphere(centre, np.array([0.04, 0.035, 0.04]))
    _, az = _spherical(verts, centre)
    return MeshPart("hair", verts, faces, _hair_colors(spec["color"], verts, az, spec["wave_seed"]))


def _beard(
    m: DressingModel,
    v: np.ndarray,
    n: np.ndarray,
    spec: dict[str, Any],
    lmk: np.ndarray,
    color: np.ndarray,
) -> tuple[list[MeshPart], np.ndarray]:
    """A beard shell (and the stubble tint per vertex, returned as a darkening factor)."""
    V = len(v)
    tint = np.zeros(V)
    if spec is None:
        return [], tint
    _, az = _spherical(v, m.centre)
    nose_y = lmk[33, 1]
    chin = lmk[8]
    region = (
        m.skin
        & (v[:, 1] < nose_y - 0.004)
        & (np.abs(az) < math.radians(105))
        & (v[:, 1] > chin[1] - 0.045)
    )
    region &= m.lips < 0.2
    mouth = np.linalg.norm((v - lmk[62])[:, :2] / [0.03, 0.018], axis=1) < 1.0
    if spec["kind"] == "goatee":
        region &= np.abs(v[:, 0]) < 0.028
    if spec["kind"] == "stubble":
        tint[region & ~mouth] = 0.35
        return [], tint
    region &= ~(mouth & (v[:, 1] > lmk[57, 1]))
    tint[region] = 0.5
    t = np.full(V, spec["thickness"])
    t *= np.clip((nose_y - 0.004 - v[:, 1]) / 0.02, 0.2, 1.0)
    verts, tri, _ = _shell(v, m.faces, region, t, n)
    if len(tri) == 0:
        return [], tint
    _, azs = _spherical(verts, m.centre)
    return [MeshPart("beard", verts, tri, _hair_colors(color, verts, azs * 1.7, 7))], tint


def _body(
    m: DressingModel, spec: dict[str, Any], rel: np.ndarray, skin_rgb: np.ndarray
) -> list[MeshPart]:
    """Neck and shoulders; ``rel`` rotates the upright body into head-model space."""
    (cx, cz), rx, rz, bottom = m.neck_ring
    s = spec["neck_scale"]
    pivot = np.array([cx, bottom + 0.01, cz])
    w = _axis_angle(rel)
    rows, cols = 8, 20
    ang = np.linspace(0, 2 * math.pi, cols, endpoint=True)
    neck = []
    for i in range(rows):
        f = i / (rows - 1)
        y = bottom + 0.015 - f * spec["neck_length"]
        ring = np.stack([cx + rx * s * np.cos(ang), np.full(cols, y), cz + rz * s * np.sin(ang)], 1)
        R = _rodrigues(w * f)
        neck.append((ring - pivot) @ R.T + pivot)
    neck_v = np.concatenate(neck)
    neck_c = np.broadcast_to(np.clip(skin_rgb * 0.92, 0, 1), neck_v.shape).copy()
    if spec["turtleneck"]:
        neck_c[cols * (rows // 3) :] = spec["color"]
    parts = [MeshPart("neck", neck_v, _grid_faces(rows, cols), neck_c)]
    # shoulders: the upper half of a rounded block (superellipsoid), collar at the neck
    top_y = bottom + 0.015 - spec["neck_length"]
    W, D, Hh = spec["shoulder_width"], 0.11, 0.14
    th = np.linspace(0, math.pi / 2, 10)  # from the top down to the middle
    ph = np.linspace(0, 2 * math.pi, 32)
    T, P = np.meshgrid(th, ph, indexing="ij")
    e = 0.45

    def sp(x: np.ndarray) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    x = W * sp(np.sin(T)) * sp(np.cos(P))
    z = D * sp(np.sin(T)) * sp(np.sin(P))
    y = top_y - Hh * (1 - sp(np.cos(T))) + 0.01
    # the top is a flat ring around the neck: pull the first rows onto the collar
    open_r = np.clip(1 - T / (math.pi / 5), 0, 1)
    x = x * (1 - open_r) + open_r * rx * s * 1.1 * np.cos(P)
    z = z * (1 - open_r) + open_r * rz * s * 1.1 * np.sin(P)
    body = np.stack([x + cx, y, z + cz], -1).reshape(-1, 3)
    body = (body - pivot) @ _rodrigues(w).T + pivot
    faces = _grid_faces(*T.shape)
    col = np.broadcast_to(np.clip(spec["color"], 0, 1), body.shape).copy()
    if spec["pattern"] == "stripes":
        col *= (0.75 + 0.25 * (np.sin(body[:, 1] * 300) > 0))[:, None]
    elif spec["pattern"] == "noise":
        col *= (0.8 + 0.2 * _smooth_field(body, spec["pattern_seed"], 50.0))[:, None]
    shade = 0.9 + 0.1 * _smooth_field(body, spec["pattern_seed"] + 1, 20.0)
    parts.append(MeshPart("body", body, faces, np.clip(col * shade[:, None], 0, 1)))
    return parts


def _glasses(m: DressingModel, lmk: np.ndarray, spec: dict[str, Any]) -> list[MeshPart]:
    parts = []
    fwd = np.array([0.0, 0.0, spec["forward"]])
    rims = []
    for eye in (range(36, 42), range(42, 48)):
        pts = lmk[list(eye)]
        c = pts.mean(0) + fwd
        width = np.linalg.norm(pts[0] - pts[3]) * spec["width"] / 2
        height = width * spec["height"]
        a = np.linspace(0, 2 * math.pi, 25)
        ring = c + np.stack([width * np.cos(a), height * np.sin(a), -0.004 * np.cos(a) ** 2], 1)
        rims.append(ring)
        v, f = _tube(ring, spec["tube"])
        parts.append(MeshPart("glasses", v, f, np.broadcast_to(spec["color"], v.shape).copy()))
        if spec["sun"]:
            fan = np.concatenate([c[None] - [0, 0, 0.001], ring[:-1]])
            k = len(ring) - 1
            tri = np.array([[0, 1 + i, 1 + (i + 1) % k] for i in range(k)])
            parts.append(
                MeshPart("lens", fan, tri, np.broadcast_to([0.04, 0.04, 0.05], fan.shape).copy())
            )
    right, left = rims  # image-left eye first (iBUG 36-41 is the subject's right)
    inner_r = right[np.argmax(right[:, 0])]
    inner_l = left[np.argmin(left[:, 0])]
    bridge = (
        np.linspace(inner_r, inner_l, 6)
        + np.array([0, 0.004, 0.002]) * np.sin(np.linspace(0, math.pi, 6))[:, None]
    )
    for path in (
        bridge,
        np.linspace(right[np.argmin(right[:, 0])], [-0.075, right[:, 1].mean() + 0.004, -0.06], 8),
        np.linspace(left[np.argmax(left[:, 0])], [0.075, left[:, 1].mean() + 0.004, -0.06], 8),
    ):
        v, f = _tube(path, spec["tube"])
        parts.append(MeshPart("glasses", v, f, np.broadcast_to(spec["color"], v.shape).copy()))
    return parts


def _hat(m: DressingModel, v: np.ndarray, n: np.ndarray, spec: dict[str, Any]) -> list[MeshPart]:
    el, az = _spherical(v, m.centre)
    line = _hairline(az, spec["depth"] + 0.25, spec["depth"] - 0.15, spec["depth"] - 0.55)
    keep = m.skin & (el > line)
    if not keep.any():
        return []
    verts, tri, _ = _shell(v, m.faces, keep, np.full(len(v), 0.022), n)
    col = (
        np.broadcast_to(spec["color"], verts.shape)
        * (0.9 + 0.1 * _smooth_field(verts, 5, 80.0))[:, None]
    )
    parts = [MeshPart("hat", verts, tri, np.clip(col, 0, 1))]
    if spec["kind"] == "cap":  # a brim in front
        front = verts[(verts[:, 2] > m.centre[2]) & (np.abs(verts[:, 0]) < 0.07)]
        if len(front):
            y0 = front[:, 1].min() + 0.005
            z0 = front[front[:, 1] < y0 + 0.01][:, 2].max(initial=m.centre[2] + 0.09)
            a = np.linspace(-math.pi / 2, math.pi / 2, 15)
            inner = np.stack(
                [0.075 * np.sin(a), np.full_like(a, y0), z0 - 0.02 + 0.02 * np.cos(a)], 1
            )
            outer = np.stack(
                [0.085 * np.sin(a), np.full_like(a, y0 - 0.01), z0 + 0.065 * np.cos(a)], 1
            )
            bv = np.concatenate([inner, outer])
            bf = _grid_faces(2, len(a))
            parts.append(
                MeshPart("hat", bv, bf, np.broadcast_to(spec["color"] * 0.85, bv.shape).copy())
            )
    return parts


def _mask(
    m: DressingModel, v: np.ndarray, n: np.ndarray, spec: dict[str, Any], lmk: np.ndarray
) -> list[MeshPart]:
    _, az = _spherical(v, m.centre)
    top = lmk[27, 1] + (lmk[30, 1] - lmk[27, 1]) * spec["top"]
    keep = m.skin & (v[:, 1] < top) & (v[:, 1] > lmk[8, 1] - 0.02) & (np.abs(az) < math.radians(80))
    if not keep.any():
        return []
    verts, tri, _ = _shell(v, m.faces, keep, np.full(len(v), 0.009), n)
    col = (
        np.broadcast_to(spec["color"], verts.shape)
        * (0.93 + 0.07 * np.sin(verts[:, 1] * 900))[:, None]
    )
    return [MeshPart("mask", verts, tri, np.clip(col, 0, 1))]


def build_dressing(
    m: DressingModel,
    vertices: np.ndarray,
    spec: dict[str, Any],
    body_rotation: np.ndarray,
    skin_rgb: np.ndarray,
) -> tuple[list[MeshPart], np.ndarray]:
    """The parts of ``spec`` (:func:`sample_dressing`) around the posed head ``vertices``.

    ``body_rotation`` rotates the upright body into head-model space (the head's
    rotation transposed, times the body's). Returns the parts and a per-vertex
    darkening of the head's skin (stubble, the skin under a beard) in [0, 1].
    """
    n = _normals(vertices, m.faces)
    lmk = m.landmarks(vertices)
    parts: list[MeshPart] = []
    parts += _hair(m, vertices, n, spec["hair"], spec["hat"])
    beard, tint = _beard(m, vertices, n, spec["beard"], lmk, spec["hair"]["color"])
    parts += beard
    parts += _body(m, spec["body"], body_rotation, skin_rgb)
    if spec["glasses"] is not None:
        parts += _glasses(m, lmk, spec["glasses"])
    if spec["hat"] is not None:
        parts += _hat(m, vertices, n, spec["hat"])
    if spec["mask"] is not None:
        parts += _mask(m, vertices, n, spec["mask"], lmk)
    return parts, tint


def body_rotation(
    head_rotation_graphics: np.ndarray, euler_deg: tuple[float, float, float], spec: dict[str, Any]
) -> np.ndarray:
    """The body's rotation in head-model space: ``R_head^T R_body`` (graphics frames), the body
    turned by a share of the head's yaw plus jitter, upright but for small pitch and roll."""
    yaw = euler_deg[0] * spec["yaw_share"] + spec["yaw_jitter"]
    Rb = _rotation(yaw, spec["pitch"], spec["roll"])
    return head_rotation_graphics.T @ Rb
