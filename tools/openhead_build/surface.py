"""Queries on the skin surface of the open head model's template, for placing landmarks.

A surface point is a :data:`Point`, ``(face index, barycentric)``, the form in
which landmarks are stored. :class:`SurfaceTools` answers the questions the
landmark and keypoint choices ask of the skin (frontal rays, edge and vertex
embeddings, the left/right mirror image of a point); the free functions work
on vertex polylines and on the mesh's openings (eyes, mouth), which are
closed loops of boundary edges.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from dad3dheads.errors import InputError

__all__ = [
    "Point",
    "SurfaceTools",
    "arc_length",
    "boundary_loops",
    "opening_arcs",
    "sample_polyline",
]

Point = tuple[int, np.ndarray]  # (face index, barycentric)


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
        from dad3dheads.headmodel.symmetry import mirror_map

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


def arc_length(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length ``(N,)`` along a polyline of ``(N, D)`` points, from 0."""
    d = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(d)])


def sample_polyline(tools: SurfaceTools, verts: list[int], fractions: np.ndarray) -> list[Point]:
    """Points at arc-length ``fractions`` (0..1) along a vertex polyline."""
    P = tools.v[verts]
    s = arc_length(P)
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


def opening_arcs(tools: SurfaceTools, loop: list[int]) -> tuple[int, int, list[int], list[int]]:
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
