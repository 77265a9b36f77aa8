"""Turning a :class:`~dad3dheads.synth.scene.Scene` into an image and its annotation.

The camera is a pinhole in the vision frame; the stored matrices follow the
dataset's conventions (``docs/conventions.md`` §2): ``MV`` maps model space to
the graphics camera (looking down -z, y up) and ``P`` maps straight to pixels
with a bottom-left origin, so ``x = c0 / c3``, ``y = H - c1 / c3`` gives the
same pixels the renderer used:

``P = [[fx, 0, -cx, 0], [0, fy, -(H - cy), 0], [0, 0, a, b], [0, 0, -1, 0]]``
with OpenGL's depth terms ``a = -(far + near) / (far - near)``,
``b = -2 far near / (far - near)``.

:func:`compose` runs in named steps (posing, dressing, camera, colours,
rendering, occlusion measure, finishing); the 2-D layers it puts behind and
over the render (backgrounds, occluders, degradations) are in
``synth/image_layers.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..data.format import Annotation
from ..geometry.projection import CLIP_FAR, CLIP_NEAR, FLIP, pinhole_projection
from ..render import Light, PerspectiveCamera, render_mesh
from .image_layers import background_image, degrade, draw_occluders
from .scene import OCCLUSION_THRESHOLD, Scene

__all__ = ["ComposeResult", "HeadModelBundle", "compose", "projection_matrix"]

NEAR, FAR = CLIP_NEAR, CLIP_FAR


@dataclass
class HeadModelBundle:
    """What composing needs from a head model."""

    layer: Any  # HeadModelLayer (float64)
    faces: np.ndarray
    bbox_vertices: np.ndarray  # vertex indices whose projection defines the head bbox
    face_triangles: np.ndarray  # bool (F,): triangles of the face region (occlusion measure)
    colors: Any  # callable (tone rgb, seed) -> (V, 3)
    head_height_m: float
    centre: np.ndarray  # model-space point placed at the image position
    # portraits (synth/dressing.py): the builders' view of the head model, and the
    # head's colours with appearance options (openhead.appearance.vertex_colors)
    dressing: Any = None
    appearance: Any = None


@dataclass
class ComposeResult:
    image: np.ndarray  # (H, W, 3) uint8
    annotation: Annotation
    bbox: tuple[float, float, float, float]
    attributes: dict[str, Any]
    mask: np.ndarray  # (H, W) head coverage before occluders / degradation
    occlusion_fraction: float


def projection_matrix(fx: float, fy: float, cx: float, cy: float, height: int) -> np.ndarray:
    """The dataset-style ``P`` of a pinhole camera (``geometry.pinhole_projection``)."""
    return pinhole_projection(fx, fy, cx, cy, height)


# -------------------------------------------------------------------- compose
def compose(
    scene: Scene, bundle: HeadModelBundle, width: int, height: int, antialias: int = 2
) -> ComposeResult:
    """Render ``scene`` at ``width x height``; return the image, annotation, bbox, attributes.

    The steps: pose the head; build its dressing (portraits); place the camera;
    colour the head; render head and dressing in one pass over the background;
    measure the head box and the face pixels the dressing hides; paint the
    occluders; apply the camera effects and degradations.
    """
    H, W = height, width
    verts = _posed_vertices(scene, bundle)
    dress = scene.dressing if bundle.dressing is not None else None
    parts: list[Any] = []
    darken = None
    if dress is not None:
        parts, darken = _dressing_parts(scene, bundle, verts, dress)
    view = _place_camera(scene, bundle, W, H)
    cam_pts = view.to_camera(verts)
    bg = _background(scene, H, W)
    colors = _head_colors(scene, bundle, dress, darken)
    all_pts, all_faces, all_colors = _with_parts(cam_pts, bundle.faces, colors, parts, view)
    res = render_mesh(
        all_pts,
        all_faces,
        view.camera,
        vertex_colors=all_colors,
        lights=_lights(scene),
        ambient=scene.ambient,
        background=bg,
        antialias=antialias,
    )
    box = _head_box(view.camera, cam_pts[bundle.bbox_vertices], W, H)
    face_pix, hidden, head_mask = _face_coverage(res, bundle, cam_pts, view.camera, bool(parts))
    image = res.image
    occ_frac = float(hidden.sum() / max(face_pix.sum(), 1))
    if scene.occluders:
        image, occ_mask = draw_occluders(image, scene, box)
        occ_frac = float(((occ_mask | hidden) & face_pix).sum() / max(face_pix.sum(), 1))
    return ComposeResult(
        image=_finish(image, scene),
        annotation=Annotation(
            vertices=verts, model_view=view.model_view, projection=view.projection
        ),
        bbox=box,
        attributes=_attributes(scene, occ_frac),
        mask=head_mask,
        occlusion_fraction=occ_frac,
    )


def _posed_vertices(scene: Scene, bundle: HeadModelBundle) -> np.ndarray:
    """The head model's vertices ``(V, 3)`` for the scene's identity, expression, jaw and eyes
    (model space: the ground truth, before the rotation and translation of ``MV``)."""
    dt = torch.float64
    with torch.no_grad():
        out = bundle.layer(
            shape=torch.as_tensor(scene.shape, dtype=dt)[None],
            expression=torch.as_tensor(scene.expression, dtype=dt)[None],
            jaw_pose=torch.as_tensor(scene.jaw_pose, dtype=dt)[None],
            eye_pose=torch.as_tensor(scene.eye_pose, dtype=dt)[None],
        )
    return out.vertices[0].numpy()


def _dressing_parts(
    scene: Scene, bundle: HeadModelBundle, verts: np.ndarray, dress: dict[str, Any]
) -> tuple[list[Any], np.ndarray]:
    """The portrait's parts around the posed head, and the darkening of its skin
    (:func:`~dad3dheads.synth.dressing.build_dressing`)."""
    from .dressing import body_rotation, build_dressing

    rel = body_rotation(scene.rotation_graphics, scene.euler_deg, dress["body"])
    return build_dressing(bundle.dressing, verts, dress, rel, scene.skin_tone)


@dataclass
class _View:
    """Where the camera sees the head from: the renderer's camera, the head's rotation and
    translation into the graphics camera frame, and the dataset's ``MV`` and ``P``."""

    camera: PerspectiveCamera
    rotation: np.ndarray  # (3, 3) model space -> graphics camera
    translation: np.ndarray  # (3,)
    model_view: np.ndarray  # (4, 4)
    projection: np.ndarray  # (4, 4)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """Model-space ``points (N, 3)`` in the camera's vision frame (the renderer's)."""
        return (points @ self.rotation.T + self.translation) @ FLIP.T


def _place_camera(scene: Scene, bundle: HeadModelBundle, W: int, H: int) -> _View:
    """The pinhole of the scene's field of view, at the distance that makes the head the
    scene's fraction of the image height, with the head centre at the scene's offset."""
    f = (H / 2) / math.tan(math.radians(scene.fov_deg) / 2)
    d = f * bundle.head_height_m / (scene.head_fraction * H)
    cx = W / 2 + scene.principal_jitter[0] * W
    cy = H / 2 + scene.principal_jitter[1] * H
    R = scene.rotation_graphics
    target = np.array([scene.offset_xy[0] * W * d / f, -scene.offset_xy[1] * H * d / f, -d])
    t = target - R @ bundle.centre
    MV = np.eye(4)
    MV[:3, :3], MV[:3, 3] = R, t
    P = projection_matrix(f, f, cx, cy, H)
    camera = PerspectiveCamera(fx=f, fy=f, cx=cx, cy=cy, width=W, height=H, near=NEAR, far=FAR)
    return _View(camera=camera, rotation=R, translation=t, model_view=MV, projection=P)


def _lights(scene: Scene) -> list[Light]:
    """The scene's lights as the renderer's."""
    return [
        Light(tuple(lt["direction"]), tuple(lt["color"]), float(lt["intensity"]))
        for lt in scene.lights
    ]


def _background(scene: Scene, H: int, W: int) -> np.ndarray:
    """The image behind the head: a portrait's photo-like kinds (``synth/photo.py``), or a
    procedural one (:func:`background_image`)."""
    if scene.style == "portrait" and scene.background["kind"] in (
        "photo",
        "mix",
        "indoor",
        "outdoor",
    ):
        from .photo import photo_background

        return photo_background(scene.background, H, W)
    return background_image(scene.background, H, W)


def _head_colors(
    scene: Scene,
    bundle: HeadModelBundle,
    dress: dict[str, Any] | None,
    darken: np.ndarray | None,
) -> np.ndarray:
    """The head's vertex colours: with the portrait's brows, freckles, make-up and beard
    shadow when the model has appearance options, the plain skin colours otherwise."""
    if dress is None or bundle.appearance is None:
        return bundle.colors(scene.skin_tone, scene.index)
    hair = np.asarray(dress["hair"]["color"])
    return bundle.appearance(
        scene.skin_tone,
        scene.index,
        brow_width=dress["brow"]["width"],
        brow_darkness=dress["brow"]["darkness"],
        brow_color=hair * 0.8 if dress["hair"]["style"] != "none" else None,
        freckles=dress["freckles"],
        lip_color=dress["lip_color"] if dress["makeup"] else None,
        eye_shadow=0.5 if dress["makeup"] else 0.0,
        darken=darken,
    )


def _with_parts(
    cam_pts: np.ndarray, faces: np.ndarray, colors: np.ndarray, parts: list[Any], view: _View
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One mesh of the head (points already in the camera frame) and the dressing ``parts``
    (moved there with the head): the head first, so face indices below ``len(faces)`` are
    the head's."""
    if not parts:
        return cam_pts, faces, colors
    offsets = np.cumsum([len(cam_pts)] + [len(p.vertices) for p in parts])
    all_pts = np.concatenate([cam_pts] + [view.to_camera(p.vertices) for p in parts])
    all_faces = np.concatenate(
        [faces] + [p.faces + o for p, o in zip(parts, offsets[:-1], strict=True)]
    )
    all_colors = np.concatenate([colors] + [p.colors for p in parts])
    return all_pts, all_faces, all_colors


def _head_box(
    camera: PerspectiveCamera, head_pts: np.ndarray, W: int, H: int
) -> tuple[float, float, float, float]:
    """The head bbox ``(x, y, w, h)``: the projected head vertices' extent, clamped to the
    image."""
    px = camera.project(head_pts)[:, :2]
    x0, y0 = np.clip(px.min(0), 0, [W, H])
    x1, y1 = np.clip(px.max(0), 0, [W, H])
    return (float(x0), float(y0), float(x1 - x0), float(y1 - y0))


def _face_coverage(
    res: Any,
    bundle: HeadModelBundle,
    cam_pts: np.ndarray,
    camera: PerspectiveCamera,
    dressed: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The face pixels of the bare head, those of them the dressing hides, and the bare
    head's coverage mask. With dressing the bare head is rendered again on its own (the
    parts must not shrink the face the occlusion measure counts from)."""
    fi = res.face_index
    F_head = len(bundle.faces)
    is_face = bundle.face_triangles
    shown = (fi >= 0) & (fi < F_head) & is_face[np.clip(fi, 0, F_head - 1)]
    if not dressed:
        return shown, np.zeros_like(shown), res.mask
    bare = render_mesh(cam_pts, bundle.faces, camera, lights=(), antialias=1)
    fb = bare.face_index
    face_pix = (fb >= 0) & is_face[np.maximum(fb, 0)]
    return face_pix, face_pix & ~shown, bare.mask


def _finish(image: np.ndarray, scene: Scene) -> np.ndarray:
    """The final ``uint8`` image: the portrait's camera effects, then the degradations."""
    if scene.photo is not None:
        from .photo import photographic

        image = photographic(image, scene.photo)
    rng = np.random.default_rng((scene.index, 7))
    if scene.degradation:
        return degrade(image, scene.degradation, rng)
    return (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)


def _attributes(scene: Scene, occ_frac: float) -> dict[str, Any]:
    """The scene's attributes with ``occlusions`` measured, in the dataset's key order."""
    attributes = dict(scene.attributes)
    attributes["occlusions"] = bool(occ_frac >= OCCLUSION_THRESHOLD)
    return {
        k: attributes[k]
        for k in ("quality", "gender", "expression", "age", "occlusions", "pose", "standard light")
        if k in attributes
    }
