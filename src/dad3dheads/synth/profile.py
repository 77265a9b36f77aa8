"""Real photos turned to new poses with exact 3D labels: 300W-LP's face profiling.

Zhu et al. (CVPR 2016, "Face Alignment Across Large Poses: A 3D Solution") made
300W-LP by fitting a 3D face model to each 300-W photo's landmarks and
re-rendering the photo's own face at larger yaw. The same recipe here, on the
head model of this project:

1. **Fit.** The head model is fitted to the photo's 68 landmarks
   (:class:`~dad3dheads.fitting.HeadFitter`, pinhole camera, the jaw line at a
   quarter weight as 2D sets draw it on the silhouette).
2. **Texture.** Every vertex the photo shows (a triangle of it is the nearest
   surface at some pixel of the fitted head's render) takes the photo's colour
   there (bilinear). A hidden vertex takes its mirror vertex's colour when that
   one is shown (faces are nearly symmetric), else its neighbours' along the
   mesh (repeated means from the known vertices: hair spreads over the scalp,
   skin over the hidden cheek).
3. **Background.** The fitted head's silhouette (dilated by a few pixels) is
   removed from the photo and filled from its surroundings (a push-pull
   pyramid: masked averages at halving resolutions, filled back from coarse to
   fine). 300W-LP instead rotates an estimated depth of the region around the
   face with the head; here hair and shoulders outside the head model stay
   where the photo has them.
4. **Turn.** The head is turned about the camera's vertical axis (yaw steps)
   and horizontal axis (pitch steps) through its rotation centre, rendered with
   the photo's colours (no new shading: the photo's light is in them) over the
   filled background, and written in the DAD-3DHeads format with the exact
   mesh, model-view and projection of the turned head.

What the photo never showed (the far cheek, under the chin) is a plausible
guess, not a measurement: the labels are exact, the pixels approximate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..data.format import Annotation
from ..data.images import load_rgb
from ..data.landmarks2d import LandmarkSample
from ..data.writer import write_sample
from ..errors import InputError
from ..geometry.euler import matrix_to_euler
from ..headmodel import HeadAssets, assets_from_model, load_head_model
from ..headmodel.frame import face_frame
from ..headmodel.symmetry import mirror_maps
from ..render.camera import PerspectiveCamera
from ..render.rasterize import render_mesh
from .scene import pose_category

__all__ = ["ProfileConfig", "Profiler", "TexturedHead", "TurnedView", "fill_holes"]

#: the jaw line's weight in the fit (a 2D set draws it on the silhouette)
JAW_WEIGHT = 0.25


@dataclass(frozen=True)
class ProfileConfig:
    """The turns made of every photo: each yaw step (degrees, the sign away from the
    face's current yaw, so the head turns further) with pitch 0, and each pitch step
    with yaw 0; ``max_yaw_deg`` drops a turn that would pass it."""

    yaw_steps: tuple[float, ...] = (15.0, 30.0, 45.0, 60.0)
    pitch_steps: tuple[float, ...] = (-20.0, 20.0)
    max_yaw_deg: float = 95.0
    dilate_px: int = 3
    antialias: int = 2

    def __post_init__(self) -> None:
        for s in (*self.yaw_steps, *self.pitch_steps):
            if not (math.isfinite(s) and -90.0 <= s <= 90.0 and s != 0):
                raise InputError(f"turn steps must be non-zero degrees in [-90, 90], got {s}")
        if not 0 < self.max_yaw_deg <= 120:
            raise InputError(f"max_yaw_deg must be in (0, 120], got {self.max_yaw_deg}")


def fill_holes(image: np.ndarray, hole: np.ndarray) -> np.ndarray:
    """``image`` ``(H, W, 3)`` float with the pixels where ``hole`` ``(H, W)`` is true filled
    from the others: push-pull (masked means at halving resolutions, then filled back
    from the coarsest level)."""
    img = np.asarray(image, np.float64)
    known = (~np.asarray(hole, bool)).astype(np.float64)
    if known.sum() == 0:
        raise InputError("nothing to fill from: the whole image is masked")
    levels = [(img * known[..., None], known)]
    while min(levels[-1][1].shape) > 1:
        c, w = levels[-1]
        H, W = w.shape
        h2, w2 = (H + 1) // 2, (W + 1) // 2
        cp = np.zeros((h2 * 2, w2 * 2, 3))
        wp = np.zeros((h2 * 2, w2 * 2))
        cp[:H, :W], wp[:H, :W] = c, w
        cs = cp.reshape(h2, 2, w2, 2, 3).sum((1, 3))
        ws = wp.reshape(h2, 2, w2, 2).sum((1, 3))
        levels.append((cs, ws))
    colour, weight = levels[-1]
    filled = colour / np.maximum(weight, 1e-12)[..., None]
    for c, w in reversed(levels[:-1]):
        H, W = w.shape
        up = np.repeat(np.repeat(filled, 2, 0), 2, 1)[:H, :W]
        mean = c / np.maximum(w, 1e-12)[..., None]
        a = np.clip(w, 0.0, 1.0)[..., None]
        filled = a * mean + (1 - a) * up
    out = img.copy()
    out[hole] = filled[hole]
    return out


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    out = mask.copy()
    for _ in range(r):
        grown = out.copy()
        grown[1:] |= out[:-1]
        grown[:-1] |= out[1:]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        out = grown
    return out


def _sample(image: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Bilinear colours ``(N, 3)`` of ``image`` at corner-origin pixels ``px`` ``(N, 2)``."""
    H, W = image.shape[:2]
    x = np.clip(px[:, 0] - 0.5, 0, W - 1)
    y = np.clip(px[:, 1] - 0.5, 0, H - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, W - 1), np.minimum(y0 + 1, H - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    top = image[y0, x0] * (1 - fx) + image[y0, x1] * fx
    bottom = image[y1, x0] * (1 - fx) + image[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


@dataclass(frozen=True)
class TexturedHead:
    """A photo's fitted head (:class:`~dad3dheads.fitting.HeadFit`), its per-vertex colours
    ``(V, 3)`` in [0, 1], and the photo with the head removed and filled ``(H, W, 3)``."""

    fit: Any
    colors: np.ndarray
    background: np.ndarray


@dataclass(frozen=True)
class TurnedView:
    """One render of a turned head: the image ``(H, W, 3)`` uint8, its fit (pose and
    camera), mesh ``(V, 3)`` model units, exact 68 landmarks ``(68, 2)`` and head points
    ``(N, 2)`` in pixels, and the face-frame pose ``(yaw, pitch, roll)`` in degrees
    (``dad3d`` convention)."""

    image: np.ndarray
    fit: Any
    mesh: np.ndarray
    landmarks_68: np.ndarray
    head_points: np.ndarray
    pose_deg: tuple[float, float, float]


def _turn(axis: str, degrees: float) -> np.ndarray:
    t = math.radians(degrees)
    c, s = math.cos(t), math.sin(t)
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


class Profiler:
    """Turns photos of faces with 68 landmarks into labelled samples at new poses
    (module docstring), for one head model."""

    def __init__(self, head_model: str = "open", config: ProfileConfig | None = None) -> None:
        from ..fitting import HeadFitter

        self.config = config or ProfileConfig()
        self.data = load_head_model(head_model)
        self.assets: HeadAssets = assets_from_model(self.data)
        self.fitter = HeadFitter(self.data, self.assets)
        self.faces = np.asarray(self.assets.faces, np.int64)
        template = np.asarray(self.data.v_template, np.float64)
        self.mirror = mirror_maps(template, self.assets)[0].numpy()
        head = self.assets.vertex_sets.get("head")
        self.box_vertices = np.asarray(head if head is not None else np.arange(len(template)))
        import torch

        lm = self.assets.landmarks_68.apply(
            torch.as_tensor(template)[None], torch.as_tensor(self.faces)
        )[0].numpy()
        self.frame = face_frame(lm)

    def _render(self, fit: Any, colors: np.ndarray | None, background: np.ndarray | None) -> Any:
        X = self.fitter.camera_vertices(fit)
        cx, cy = fit.principal
        cam = PerspectiveCamera(fit.focal, fit.focal, cx, cy, fit.width, fit.height)
        kw: dict[str, Any] = {"lights": (), "ambient": 1.0, "specular": 0.0}
        if colors is not None:
            kw["vertex_colors"] = colors
        return render_mesh(
            X, self.faces, cam, background=background, antialias=self.config.antialias, **kw
        )

    def texture(self, image: np.ndarray, fit: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-vertex colours ``(V, 3)`` in [0, 1] from the photo, which vertices the photo
        shows ``(V,)``, and the fitted head's silhouette ``(H, W)`` bool."""
        res = self._render(fit, None, None)
        shown_faces = np.unique(res.face_index[res.face_index >= 0])
        shown = np.zeros(self.data.num_vertices, bool)
        shown[self.faces[shown_faces].ravel()] = True
        px, _ = fit.project(self.fitter.mesh(fit))
        colors = _sample(image, px)
        mirror_ok = ~shown & shown[self.mirror]
        colors[mirror_ok] = colors[self.mirror[mirror_ok]]
        known = shown | mirror_ok
        if not known.any():
            raise InputError("the fitted head is not in the image")
        colors = self._spread(colors, known)
        return colors, shown, res.mask > 0.5

    def _spread(self, colors: np.ndarray, known: np.ndarray, steps: int = 60) -> np.ndarray:
        """Colours of the unknown vertices from their known neighbours along the mesh
        (repeated neighbour means, the known ones fixed): hair spreads over the scalp,
        skin over the hidden cheek; what stays unreached gets the known mean."""
        adj = self._adjacency
        out = np.where(known[:, None], colors, 0.0)
        have = known.astype(np.float64)
        for _ in range(steps):
            total = adj @ (out * have[:, None])
            count = adj @ have
            new = ~known & (count > 0)
            out[new] = total[new] / count[new, None]
            have = np.maximum(have, new.astype(np.float64))
        out[have == 0] = colors[known].mean(0)
        return out

    @property
    def _adjacency(self) -> Any:
        if not hasattr(self, "_adj"):
            from scipy import sparse

            f = self.faces
            rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
            cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
            n = self.data.num_vertices
            adj = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
            adj.data[:] = 1.0
            self._adj = adj
        return self._adj

    def face_pose_deg(self, rotation: np.ndarray) -> tuple[float, float, float]:
        """(yaw, pitch, roll), degrees, ``dad3d`` convention, of the face frame."""
        import torch

        angles = matrix_to_euler(torch.as_tensor(rotation @ self.frame.T), "dad3d").numpy()
        return tuple(float(a) for a in np.degrees(angles))  # type: ignore[return-value]

    def prepare(
        self, image: np.ndarray, landmarks: np.ndarray, visible: np.ndarray | None = None
    ) -> TexturedHead:
        """Fit the head model to a photo's 68 landmarks (``image`` ``(H, W, 3)`` uint8 or
        floats in [0, 1]), take its colours and fill the background behind it."""
        if image.dtype == np.uint8:
            image = image.astype(np.float64) / 255.0
        H, W = image.shape[:2]
        weight = np.ones(68) if visible is None else np.asarray(visible, np.float64)
        weight[:17] *= JAW_WEIGHT
        fit = self.fitter.fit(W, H, landmarks=landmarks, visibility=weight).fit
        colors, _, silhouette = self.texture(image, fit)
        background = fill_holes(image, _dilate(silhouette, self.config.dilate_px))
        return TexturedHead(fit, colors, background)

    def turned(
        self,
        head: TexturedHead,
        yaw_deg: float,
        pitch_deg: float,
        shift_px: tuple[float, float] = (0.0, 0.0),
    ) -> TurnedView:
        """``head`` turned by ``yaw_deg`` (about the camera's vertical axis; + turns the
        face toward image right) and then ``pitch_deg`` (about its horizontal axis; +
        looks down), through its rotation centre, and moved by ``shift_px`` (image
        pixels at the head's depth): the render and its exact labels."""
        # vision frame: +yaw of ours turns the face toward image right (about -y of the
        # camera, y down); +pitch looks down (about +x)
        fit = head.fit
        R_turn = _turn("x", pitch_deg) @ _turn("y", -yaw_deg)
        t = np.asarray(fit.translation, np.float64).copy()
        t[:2] += np.asarray(shift_px, np.float64) * t[2] / fit.focal
        turned = replace(fit, rotation=R_turn @ fit.rotation, translation=t)
        image = self._render(turned, head.colors, head.background).image
        mesh = self.fitter.mesh(turned)
        import torch

        lm3 = self.assets.landmarks_68.apply(
            torch.as_tensor(mesh)[None], torch.as_tensor(self.faces)
        )[0].numpy()
        landmarks, _ = turned.project(lm3)
        box_px, _ = turned.project(mesh[self.box_vertices])
        return TurnedView(
            image=np.clip(np.round(image * 255), 0, 255).astype(np.uint8),
            fit=turned,
            mesh=mesh,
            landmarks_68=landmarks,
            head_points=box_px,
            pose_deg=self.face_pose_deg(turned.rotation),
        )

    def profile(
        self, sample: LandmarkSample, dataset_dir: Path, split: str, prefix: str
    ) -> list[Any]:
        """Fit, texture and turn one photo; write each turn as ``<prefix>_<k>``; the
        records written (the original pose first, as ``<prefix>_0``)."""
        image = load_rgb(sample.image, exif_orientation=False)
        H, W = image.shape[:2]
        head = self.prepare(image, sample.landmarks, sample.visible)
        yaw0, _, _ = self.face_pose_deg(head.fit.rotation)
        side = 1.0 if yaw0 >= 0 else -1.0
        turns: list[tuple[str, float]] = [("y", 0.0)]
        turns += [("y", side * s) for s in self.config.yaw_steps]
        turns += [("x", s) for s in self.config.pitch_steps]
        records = []
        for k, (axis, deg) in enumerate(turns):
            R_turn = _turn("y", -deg) if axis == "y" else _turn("x", deg)
            yaw, pitch, roll = self.face_pose_deg(R_turn @ head.fit.rotation)
            if abs(yaw) > self.config.max_yaw_deg:
                continue
            view = self.turned(head, deg if axis == "y" else 0.0, deg if axis == "x" else 0.0)
            turned = view.fit
            annotation = Annotation(view.mesh, turned.model_view(), turned.projection())
            x0, y0 = np.clip(view.head_points.min(0), 0, [W, H])
            x1, y1 = np.clip(view.head_points.max(0), 0, [W, H])
            if not (x1 > x0 and y1 > y0):
                continue
            box = (float(x0), float(y0), float(x1 - x0), float(y1 - y0))
            attrs = {"pose": pose_category(yaw, pitch, roll), "quality": "hq"}
            records.append(
                write_sample(
                    dataset_dir, split, f"{prefix}_{k}", view.image, annotation, box, attrs
                )
            )
        return records


def profile_photos(
    samples: Sequence[LandmarkSample],
    root: str | Path,
    split: str = "train",
    head_model: str = "open",
    config: ProfileConfig | None = None,
    progress: bool = True,
) -> Path:
    """Profile every photo of ``samples`` into ``root``'s ``split`` (the DAD-3DHeads
    layout); the split file written. A photo whose fit or render fails stops the
    run with its name; the split file is written only when all are done."""
    from tqdm import tqdm

    from ..data.writer import prepare_dataset_dir, write_split

    dataset_dir = prepare_dataset_dir(root, [split])
    profiler = Profiler(head_model, config)
    records = []
    for n, s in enumerate(tqdm(samples, desc="profile", unit="photo", disable=not progress)):
        try:
            records += profiler.profile(s, dataset_dir, split, f"p{n:05d}")
        except InputError as exc:
            raise InputError(f"{s.image}: {exc}") from exc
    return write_split(dataset_dir, split, records)
