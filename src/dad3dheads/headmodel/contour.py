"""The jaw line as 2D datasets draw it: on the face's visible silhouette.

A head model's 17 jaw landmarks (iBUG 0-16) are fixed points of the skin, so on a
turned head the far side's points fall inside the face, where no one can see
them. 2D landmark sets (300-W, and AFLW2000-3D's refits, made by fitting with
"landmark marching", Zhu et al. 2016) put them on the silhouette instead. This
module moves them there, from the posed mesh:

* each jaw landmark ``j`` (except the chin, 8) has a fixed **strip**: the skin
  vertices of the template at its height (within half the height step to its
  neighbours, at least 3 mm), on its side of the face, no farther out than it and
  not behind it (toward the face's front);
* on a posed head, the silhouette point of ``j`` is the strip's vertex (or ``j``
  itself) that lies farthest outward in the image, along the projected direction
  of the model's x axis on ``j``'s side. On the side turned toward the camera the
  landmark itself stays outermost, on the far side the strip's outline wins;
* only a side turned away moves: by 5 degrees or less its points stay, from 25
  degrees on they are the silhouette's, blended in between (:data:`BLEND_DEG`).

The 3D-consistent points stay the model's own (``landmarks_68_3d`` of a
prediction); docs/conventions.md §9 says which output uses which.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["JawContour"]

#: vertex sets that are never skin of the silhouette
_NOT_SKIN = ("eyeballs", "mouth_cavity", "eye_cavities")
CHIN = 8
MIN_BAND = 0.003  # metres
#: the turn of a side away from the camera (degrees) over which its jaw points go from the
#: fixed skin points to the silhouette: frontal faces keep theirs (300-W's frontal jaw
#: lines are the model's points, and the silhouette scored worse there: docs/experiments.md)
BLEND_DEG = (5.0, 25.0)


class JawContour:
    """The strips of one head model (module docstring), ready to march posed meshes."""

    def __init__(self, template: np.ndarray, jaw: np.ndarray, vertex_sets: dict) -> None:
        """``template`` ``(V, 3)`` model space, metres; ``jaw`` ``(17, 3)`` its jaw
        landmarks; ``vertex_sets`` the head assets' sets (``skin`` is required)."""
        v = np.asarray(template, np.float64)
        jaw = np.asarray(jaw, np.float64)
        if "skin" not in vertex_sets:
            raise ValueError("the head model has no 'skin' vertex set for the jaw contour")
        skin = set(np.asarray(vertex_sets["skin"]).tolist())
        for name in _NOT_SKIN:
            skin -= set(np.asarray(vertex_sets.get(name, [])).tolist())
        idx = np.array(sorted(skin), dtype=np.int64)
        vs = v[idx]
        self.strips: list[np.ndarray] = []
        self.sides = np.sign(jaw[:, 0])
        for j in range(17):
            if j == CHIN:
                self.strips.append(np.zeros(0, np.int64))
                continue
            steps = [abs(jaw[j, 1] - jaw[k, 1]) for k in (j - 1, j + 1) if 0 <= k < 17]
            band = max(0.5 * min(steps), MIN_BAND)
            side = self.sides[j]
            keep = (
                (np.abs(vs[:, 1] - jaw[j, 1]) < band)
                & (vs[:, 0] * side > 0)
                & (np.abs(vs[:, 0]) <= abs(jaw[j, 0]) + 0.002)
                & (vs[:, 2] >= jaw[j, 2] - 0.002)
            )
            self.strips.append(idx[keep])

    @classmethod
    def for_model(cls, template: np.ndarray, assets: object) -> JawContour:
        """From a head model's template and its :class:`HeadAssets`."""
        import torch

        faces = torch.as_tensor(np.asarray(assets.faces, np.int64))  # type: ignore[attr-defined]
        v = torch.as_tensor(np.asarray(template, np.float64))[None]
        lm = assets.landmarks_68.apply(v, faces)[0].numpy()  # type: ignore[attr-defined]
        return cls(template, lm[:17], assets.vertex_sets)  # type: ignore[attr-defined]

    def march(self, vertices: np.ndarray, rotation: np.ndarray, jaw: np.ndarray) -> np.ndarray:
        """The 17 silhouette jaw points ``(17, 2)`` of one posed head: ``vertices``
        ``(V, >=2)`` its mesh in image pixels, ``rotation`` ``(3, 3)`` its vision-frame
        rotation (model to camera), ``jaw`` ``(17, 2)`` its jaw landmarks in pixels."""
        pts = np.asarray(vertices, np.float64)[:, :2]
        jaw = np.asarray(jaw, np.float64)
        axis = np.asarray(rotation, np.float64)[:2, 0]
        norm = np.linalg.norm(axis)
        out = jaw.copy()
        if norm < 1e-9:  # the model's x axis points at the camera: no outward direction
            return out
        axis = axis / norm
        # how far each side is turned away: the model's x axis's depth component; a side
        # turned toward the camera, or within 5 degrees of frontal, keeps its points,
        # one turned away by 25 degrees or more takes the silhouette, and between the
        # two they blend (no jump from frame to frame in a video)
        away = float(np.asarray(rotation, np.float64)[2, 0])
        lo, hi = math.sin(math.radians(BLEND_DEG[0])), math.sin(math.radians(BLEND_DEG[1]))
        for j, strip in enumerate(self.strips):
            if len(strip) == 0:
                continue
            w = min(max((self.sides[j] * away - lo) / (hi - lo), 0.0), 1.0)
            if w == 0.0:
                continue
            direction = axis * self.sides[j]
            cand = pts[strip]
            k = int(np.argmax(cand @ direction))
            if cand[k] @ direction > jaw[j] @ direction:
                out[j] = (1 - w) * jaw[j] + w * cand[k]
        return out
