"""Names of the head model's points, so that a pin can be listed as "nose tip", not
``f3315``.

A pin is named by the 68-landmark it is (iBUG order, the subject's own left and right,
as the head model's regions are named): a ``{face, bary}`` pin on a landmark's own
point of the embedding, or a ``{vertex}`` pin on the vertex nearest to a landmark's
point on the mean head. Any other point is named by its region: the head model's
keypoint region it belongs to (``nose left wing``, ``right eye top``, ...), else its
vertex set among :data:`INNER_SETS` (``left eyeball``, ``mouth cavity``, ...), else
the nearest keypoint region within :data:`REGION_REACH` metres on the mean head,
else the first of its vertex sets in :data:`SET_ORDER` (``lips``, ``face``, ...)
with its side (``face, left side``). A ``{face, bary}`` pin off the landmarks is
named by its heaviest corner.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["INNER_SETS", "LANDMARK_NAMES_68", "REGION_REACH", "SET_ORDER", "PointNames"]


def _landmark_names() -> list[str]:
    jaw = [f"jaw {i}" for i in range(1, 18)]
    jaw[8] = "chin"
    brows = [f"right brow {i}" for i in range(1, 6)] + [f"left brow {i}" for i in range(5, 0, -1)]
    nose = ["nose bridge 1", "nose bridge 2", "nose bridge 3", "nose tip"]
    nose += ["nose right wing", "right nostril", "nose base", "left nostril", "nose left wing"]
    eyes = [
        "right eye outer corner",
        "right eye top outer",
        "right eye top inner",
        "right eye inner corner",
        "right eye bottom inner",
        "right eye bottom outer",
        "left eye inner corner",
        "left eye top inner",
        "left eye top outer",
        "left eye outer corner",
        "left eye bottom outer",
        "left eye bottom inner",
    ]
    lips = [
        "mouth right corner",
        "upper lip right 2",
        "upper lip right 1",
        "upper lip centre",
        "upper lip left 1",
        "upper lip left 2",
        "mouth left corner",
        "lower lip left 2",
        "lower lip left 1",
        "lower lip centre",
        "lower lip right 1",
        "lower lip right 2",
        "mouth right inner corner",
        "upper lip inner right",
        "upper lip inner centre",
        "upper lip inner left",
        "mouth left inner corner",
        "lower lip inner left",
        "lower lip inner centre",
        "lower lip inner right",
    ]
    return jaw + brows + nose + eyes + lips


#: the 68 landmarks' names, iBUG order (0: the subject's right ear end of the jaw line;
#: 36: the right eye's outer corner), "right" and "left" the subject's own
LANDMARK_NAMES_68 = _landmark_names()
assert len(LANDMARK_NAMES_68) == 68 and len(set(LANDMARK_NAMES_68)) == 68

#: the vertex sets inside the head (named before a nearby keypoint region could name them)
INNER_SETS = ("left_eyeball", "right_eyeball", "eye_cavities", "mouth_cavity")
#: the vertex sets a point is named by when no keypoint region names it, first match wins
SET_ORDER = ("lips", "neck", "face", "head", "skin")
#: how far (metres, on the mean head) a vertex may lie from a keypoint region to take its name
REGION_REACH = 0.01
#: within this distance of the middle (metres) a side is "centre"
_MIDDLE = 0.005
_SIDED = {"eye_cavities", "neck", "face", "head", "skin"}


class PointNames:
    """Every vertex's name and the landmarks' (module docstring).

    Args:
        template: ``(V, 3)`` the mean head (model space, metres, +x the subject's left).
        landmark_faces, landmark_bary: the 68-landmark embedding.
        faces: ``(F, 3)`` the mesh's triangles.
        regions: keypoint regions, ``{"group/name": vertex indices}``.
        vertex_sets: named vertex lists.
    """

    def __init__(
        self,
        template: np.ndarray,
        landmark_faces: np.ndarray,
        landmark_bary: np.ndarray,
        faces: np.ndarray,
        regions: Mapping[str, np.ndarray],
        vertex_sets: Mapping[str, np.ndarray],
    ) -> None:
        v = np.asarray(template, np.float64)
        self.faces = np.asarray(faces, np.int64)
        self.landmark_faces = np.asarray(landmark_faces, np.int64)
        self.landmark_bary = np.asarray(landmark_bary, np.float64)
        corners = self.faces[self.landmark_faces]  # (68, 3)
        points = (v[corners] * self.landmark_bary[..., None]).sum(1)
        #: ``{vertex: landmark}``: the vertex nearest to each landmark's point
        self.landmark_vertex = {
            int(np.argmin(((v - p) ** 2).sum(1))): i for i, p in enumerate(points)
        }
        self.names: list[str] = []
        index = np.full(len(v), -1, np.int64)

        def name_id(text: str) -> int:
            if text not in self.names:
                self.names.append(text)
            return self.names.index(text)

        def by_sets(keys: tuple[str, ...]) -> None:
            for key in keys:
                if key not in vertex_sets:
                    continue
                idx = np.asarray(vertex_sets[key], np.int64)
                for i in idx[index[idx] < 0]:
                    index[i] = name_id(_set_name(key, float(v[i, 0])))

        members = [(_region_name(k), np.asarray(idx, np.int64)) for k, idx in regions.items()]
        for text, idx in members:
            free = idx[index[idx] < 0]
            index[free] = name_id(text)
        by_sets(INNER_SETS)
        if members:
            kp = np.concatenate([idx for _, idx in members])
            owner = np.concatenate([np.full(len(idx), j) for j, (_, idx) in enumerate(members)])
            rest = np.flatnonzero(index < 0)
            d2 = ((v[rest, None] - v[kp][None]) ** 2).sum(-1)
            near = d2.argmin(1)
            close = d2[np.arange(len(rest)), near] <= REGION_REACH**2
            for r, j in zip(rest[close], owner[near[close]], strict=True):
                index[r] = name_id(members[j][0])
        by_sets(SET_ORDER)
        other = np.flatnonzero(index < 0)
        for k in other:
            index[k] = name_id(_set_name("head model", float(v[k, 0])))
        for vert, lmk in self.landmark_vertex.items():
            index[vert] = name_id(LANDMARK_NAMES_68[lmk])
        #: ``(V,)`` each vertex's entry in :attr:`names`
        self.index = index

    def of_vertex(self, vertex: int) -> str:
        return self.names[int(self.index[vertex])]

    def of_pin(self, pin: Mapping[str, Any]) -> str:
        """A stored pin's name (``{vertex}`` or ``{face, bary}``)."""
        if "vertex" in pin:
            return self.of_vertex(int(pin["vertex"]))
        face = int(pin["face"])
        bary = np.asarray(pin["bary"], np.float64)
        for i in np.flatnonzero(self.landmark_faces == face):
            if np.abs(self.landmark_bary[i] - bary).max() < 1e-4:
                return LANDMARK_NAMES_68[int(i)]
        return self.of_vertex(int(self.faces[face][int(np.argmax(bary))]))

    def of_pins(self, pins: Sequence[Mapping[str, Any]]) -> list[str]:
        return [self.of_pin(p) for p in pins]

    def to_json(self) -> dict[str, Any]:
        """``names`` (each once) and ``index`` ``(V,)`` (each vertex's name in ``names``)."""
        return {"names": list(self.names), "index": self.index.tolist()}


def _region_name(key: str) -> str:
    """``"nose/nose_left_wing"`` -> ``"nose left wing"``; ``"eyes/left_eye_top"`` ->
    ``"left eye top"``."""
    return key.rsplit("/", 1)[-1].replace("_", " ")


def _set_name(key: str, x: float) -> str:
    text = key.replace("_", " ").replace("cavities", "cavity")
    if key not in _SIDED and key != "head model":
        return text
    side = "centre" if abs(x) < _MIDDLE else ("left side" if x > 0 else "right side")
    return f"{text}, {side}"
