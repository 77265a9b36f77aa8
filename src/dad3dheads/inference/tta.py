"""Test-time augmentation: views of a crop, each undone, averaged.

Each view is an invertible transform of the crop: a zoom about its centre by
``z``, then a shift by ``d`` crop pixels (``q' = z (q - S/2) + S/2 + d``), and
optionally a left/right mirror. The network (:class:`~dad3dheads.model.regressor.HeadRegressor`)
runs once per view; :func:`undo` maps its pass back to the original crop, and
:func:`average` combines the passes there: model-space shapes (a mirrored one
through the head model's mirror map), rotations by their chordal mean, the
weak-perspective factor ``1 + s``, the translation, the log focal length and
the landmark head's points. The averaged shape is then posed once by the
averaged camera (:func:`infer`). Nothing here depends on the network's layout:
only on what a :class:`~dad3dheads.model.regressor.Pass` holds.

The ``params`` of the result are the average's too: the 6D rotation of the
averaged rotation, the averaged translation and scale, and the shape,
expression and jaw coefficients averaged over the unmirrored views (a mirrored
view's coefficients describe the mirrored head; its shape enters the average
through its mirrored vertices).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import torch
from torch import Tensor

from ..defaults import LANDMARK_SOURCES, SHIFT_RANGE, ZOOM_RANGE
from ..errors import InputError
from ..geometry.crop import CropBatch
from ..geometry.rotations import nearest_rotation
from ..model.regressor import HeadRegressor, Pass, pose_to_crop
from ..model.spec import HeadParams
from ..preprocess import normalize_images

__all__ = [
    "CropInference",
    "View",
    "average",
    "check_shifts",
    "check_zooms",
    "diagonal_shifts",
    "infer",
    "undo",
    "views",
    "zoom_crops",
]


def diagonal_shifts(shift: float) -> tuple[tuple[float, float], ...]:
    """The test-time shifts of ``dad3d predict`` / ``predict-dataset`` (crop pixels):
    the crop itself for ``shift`` 0, else it and its four diagonal shifts by
    ``shift`` (an ``InputError`` outside :data:`~dad3dheads.defaults.SHIFT_RANGE`)."""
    lo, hi = SHIFT_RANGE
    if not lo <= shift <= hi:
        raise InputError(f"shift must be in [{lo:g}, {hi:g}] crop pixels, got {shift}")
    if shift == 0:
        return ((0.0, 0.0),)
    s = float(shift)
    return ((0.0, 0.0), (s, s), (-s, -s), (s, -s), (-s, s))


def check_shifts(shifts: Sequence[Sequence[float]]) -> tuple[tuple[float, float], ...]:
    """``shifts`` as ``(dx, dy)`` float pairs, or an ``InputError`` unless non-empty and
    each component within ``+-`` the top of :data:`~dad3dheads.defaults.SHIFT_RANGE`."""
    hi = SHIFT_RANGE[1]
    out = []
    for d in shifts:
        pair = tuple(float(v) for v in d)
        if len(pair) != 2 or not all(abs(v) <= hi for v in pair):
            raise InputError(f"shifts must be (dx, dy) pairs within +-{hi:g} crop pixels, got {d}")
        out.append(pair)
    if not out:
        raise InputError("shifts must not be empty (use ((0, 0),) for the crop itself)")
    return tuple(out)


def check_zooms(zooms: Sequence[float]) -> tuple[float, ...]:
    """``zooms`` as floats, or an ``InputError`` unless non-empty and within
    :data:`~dad3dheads.defaults.ZOOM_RANGE`."""
    lo, hi = ZOOM_RANGE
    if not zooms or not all(lo <= z <= hi for z in zooms):
        raise InputError(f"zooms must be factors in [{lo:g}, {hi:g}], got {tuple(zooms)}")
    return tuple(float(z) for z in zooms)


def zoom_crops(images: Tensor, factor: float, shift: tuple[float, float] = (0.0, 0.0)) -> Tensor:
    """ImageNet-normalised crops ``(B, 3, S, S)`` zoomed about their centre by ``factor``,
    then shifted by ``shift`` ``(dx, dy)`` crop pixels (crop pixels move as
    ``q = factor (p - S/2) + S/2 + shift``), borders black as the training
    augmentation makes them; channels-last memory."""
    black = normalize_images(torch.zeros(1, 3, 1, 1, device=images.device))
    B, _, S, _ = images.shape
    theta = torch.zeros(B, 2, 3, device=images.device)
    theta[:, 0, 0] = theta[:, 1, 1] = 1.0 / factor
    theta[:, 0, 2] = -2.0 * shift[0] / (S * factor)
    theta[:, 1, 2] = -2.0 * shift[1] / (S * factor)
    grid = torch.nn.functional.affine_grid(theta, [B, 3, S, S], align_corners=False)
    x = torch.nn.functional.grid_sample(
        images.float() - black, grid, mode="bilinear", padding_mode="zeros", align_corners=False
    )
    return (x + black).contiguous(memory_format=torch.channels_last)


@dataclass(frozen=True)
class View:
    """A test-time view of a crop: zoom ``zoom`` about its centre, shift by ``shift``
    ``(dx, dy)`` crop pixels, then mirror left/right when ``mirrored``."""

    zoom: float = 1.0
    shift: tuple[float, float] = (0.0, 0.0)
    mirrored: bool = False

    @property
    def is_identity(self) -> bool:
        return self.zoom == 1.0 and self.shift == (0.0, 0.0) and not self.mirrored


def views(
    flip: bool, zooms: Sequence[float] = (1.0,), shifts: Sequence[Sequence[float]] = ((0.0, 0.0),)
) -> list[View]:
    """Every combination, in the order they are run: zooms, then shifts, then the
    crop and (with ``flip``) its mirror."""
    flips = (False, True) if flip else (False,)
    return [View(z, d, m) for z in check_zooms(zooms) for d in check_shifts(shifts) for m in flips]


@dataclass
class _Undone:
    """A pass mapped back to the original crop (:func:`undo`): the terms averaged."""

    terms: dict[str, Tensor]
    params: HeadParams
    mirrored: bool
    identity: bool = False


def undo(p: Pass, view: View, size: int, maps: tuple[Tensor, Tensor] | None) -> _Undone:
    """``p``, the pass of ``view``'s crops, in the original crop's frame.

    A mirrored pass is mirrored back (rotation ``M R M``, translation and anchor x
    negated, vertices through the mirror map ``maps[0]``, landmark-head points
    through ``maps[1]``); then the zoom and shift are undone: crop pixels move as
    ``q = (q' - d - S/2) / z + S/2``, so ``1 + s`` and the translation divide by
    ``z`` after the shift, and the focal length (crop units) too. Rotations do not
    change.
    """
    R, t, v, head, a = p.rotation, p.translation, p.vertices, p.landmarks, p.anchor
    if view.mirrored:
        # the shapes are averaged in model space (the mirrored one through the mirror
        # map), then posed by the averaged camera: averaging posed points instead blends
        # two poses, which raised Chamfer on atypical poses of the fresh split from 3.53
        # to 4.82 (docs/experiments.md)
        if maps is None:
            raise InputError("a mirrored view needs the head model's mirror maps")
        mm, lm = (m.to(v.device) for m in maps)
        Mr = torch.diag(torch.tensor([-1.0, 1.0, 1.0], device=v.device)).to(R.dtype)
        R, t, v = Mr @ R @ Mr, t * Mr.diagonal()[:2], v[:, mm] * Mr.diagonal()
        a = a * Mr.diagonal()[:2]
        head = head[:, lm]
        head[..., 0] = size - head[..., 0]
    z = view.zoom
    dt = torch.tensor(view.shift, dtype=t.dtype, device=t.device)
    terms = {
        "R": R,
        "t": (t - 2.0 * dt / size) / z,
        "k": p.factor / z,
        "v": v,
        "head": (head - dt.to(head.dtype) - size / 2) / z + size / 2,
        "anchor": (a - 2.0 * dt / size) / z,
    }
    if p.log_focal is not None:  # focal length in crop units: times z
        terms["log_f"] = p.log_focal - math.log(z)
    return _Undone(terms, p.params, view.mirrored, view.is_identity)


@dataclass
class Averaged:
    """The views' average in the original crop (:func:`average`)."""

    rotation: Tensor
    translation: Tensor
    factor: Tensor
    vertices: Tensor
    landmarks: Tensor
    log_focal: Tensor | None
    anchor: Tensor
    params: HeadParams


def average(passes: Sequence[_Undone]) -> Averaged:
    """The mean of undone passes: rotations by their chordal mean (the nearest rotation
    to their sum), everything else arithmetically; ``params`` the average's own."""
    sums: dict[str, Tensor] = {}
    for u in passes:
        for name, value in u.terms.items():
            sums[name] = sums[name] + value if name in sums else value
    n = len(passes)
    R = sums["R"] if n == 1 else nearest_rotation(sums["R"])
    t, k = sums["t"] / n, sums["k"] / n
    plain = [u.params for u in passes if not u.mirrored] or [passes[0].params]
    # the base of the params (the depth translation, which no view changes): the crop as
    # it is when it was run, else the first view
    first = next((u.params for u in passes if u.identity), passes[0].params)
    coeffs = {  # (one view: x / 1, the network's own values exactly)
        name: sum((getattr(q, name) for q in plain[1:]), getattr(plain[0], name)) / len(plain)
        for name in ("shape", "expression", "jaw")
    }
    params = replace(
        first,
        rotation=torch.cat([R[..., 0], R[..., 1]], dim=-1).to(first.rotation.dtype),
        translation=_with_z(first.translation, t) if n > 1 else first.translation,
        scale=(k - 1.0).to(first.scale.dtype) if n > 1 else first.scale,
        **coeffs,
    )
    return Averaged(
        rotation=R,
        translation=t,
        factor=k,
        vertices=sums["v"] / n,
        landmarks=sums["head"] / n,
        log_focal=sums["log_f"] / n if "log_f" in sums else None,
        anchor=sums["anchor"] / n,
        params=params,
    )


def _with_z(translation: Tensor, xy: Tensor) -> Tensor:
    out = translation.clone()
    out[:, :2] = xy.to(out.dtype)
    return out


@dataclass
class CropInference:
    """:func:`infer` on a batch of crops.

    Attributes:
        vertices: ``(B, V, 3)`` model space, shape / expression / jaw only.
        crop_points: ``(B, V, 3)`` the posed mesh in crop pixels (x, y, depth).
        landmarks: ``(B, 68, 2)`` crop pixels, from the source asked for (``mesh``:
            the decoded mesh's 68; ``head``: the landmark head's; ``fused``: their mean).
        params: the parameters of the averaged result (module docstring).
        rotation_net: ``(B, 3, 3)`` the rotation in the network's frame.
        rotation: ``(B, 3, 3)`` the camera-frame rotation (the benchmark's).
        translation: ``(B, 2)`` the weak-perspective translation used.
        focal: ``(B,)`` image-pixel focal lengths used, ``None`` for camera-frame models.
        scale: ``(B, 1)`` the weak-perspective ``s`` used (the factor is ``1 + s``).
        anchor: ``(B, 2)`` where the viewing ray meets the crop, translation units.
    """

    vertices: Tensor
    crop_points: Tensor
    landmarks: Tensor
    params: Any
    rotation_net: Tensor
    rotation: Tensor
    translation: Tensor
    focal: Tensor | None
    scale: Tensor
    anchor: Tensor


@torch.no_grad()
def infer(
    model: HeadRegressor,
    images: Tensor,
    crop: CropBatch | Tensor,
    image_size: Tensor,
    focal: float | None = None,
    flip: bool = False,
    landmarks: str = "fused",
    zooms: Sequence[float] = (1.0,),
    shifts: Sequence[Sequence[float]] = ((0.0, 0.0),),
    network: Callable[[Sequence[Tensor]], list[Pass]] | None = None,
) -> CropInference:
    """``model`` on ImageNet-normalised crops ``(B, 3, S, S)``, averaged over the views
    ``flip`` x ``zooms`` x ``shifts`` (:func:`views`; a model whose head model is not
    left/right symmetric runs no mirrored view), then posed once.

    ``network``: what runs the views' crops, one :class:`Pass` per view's batch
    (``None``: ``model.run`` on each view in turn; the ONNX backend,
    :class:`~dad3dheads.inference.onnx_backend.OnnxNetwork`, runs them all as one
    batch). Undoing and averaging the views is the same for every backend.

    ``crop`` (a :class:`~dad3dheads.geometry.crop.CropBatch`, or a dataset batch's
    packed ``(B, 5)`` tensor) and ``image_size`` ``(B, 2)`` place each crop in its
    image (for the viewing-ray correction); ``landmarks``: ``mesh``, ``head`` or ``fused``
    (:class:`CropInference`).
    """
    if landmarks not in LANDMARK_SOURCES:
        raise InputError(f"landmarks must be one of {LANDMARK_SOURCES}, got {landmarks!r}")
    crops = CropBatch.of(crop)
    S = model.image_size
    x = images.contiguous(memory_format=torch.channels_last)
    maps = model.flip_maps() if flip else None
    todo = views(maps is not None, zooms, shifts)
    inputs = []
    for view in todo:
        xz = (
            x
            if view.zoom == 1.0 and view.shift == (0.0, 0.0)
            else zoom_crops(x, view.zoom, view.shift)
        )
        inputs.append(xz.flip(-1) if view.mirrored else xz)
    passes = [model.run(xv) for xv in inputs] if network is None else network(inputs)
    undone = [undo(p, view, S, maps) for p, view in zip(passes, todo, strict=True)]
    avg = average(undone)
    scale = avg.factor - 1.0
    crop_pts = pose_to_crop(avg.vertices, avg.rotation, scale, avg.translation, S)
    mesh = model.landmarks68(crop_pts[..., :2])
    head = avg.landmarks
    lmk = {"mesh": mesh, "head": head, "fused": (mesh + head) / 2}[landmarks]
    R_cam, f = model.camera_rotation(
        avg.rotation, avg.anchor, avg.log_focal, crops, image_size, focal=focal
    )
    return CropInference(
        avg.vertices,
        crop_pts,
        lmk,
        avg.params,
        avg.rotation,
        R_cam,
        avg.translation,
        f,
        scale,
        avg.anchor,
    )
