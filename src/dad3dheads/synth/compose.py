"""Turning a :class:`~dad3dheads.synth.scene.Scene` into an image and its annotation.

The camera is a pinhole in the vision frame; the stored matrices follow the
dataset's conventions (``docs/conventions.md`` §2): ``MV`` maps model space to
the graphics camera (looking down -z, y up) and ``P`` maps straight to pixels
with a bottom-left origin, so ``x = c0 / c3``, ``y = H - c1 / c3`` gives the
same pixels the renderer used:

``P = [[fx, 0, -cx, 0], [0, fy, -(H - cy), 0], [0, 0, a, b], [0, 0, -1, 0]]``
with OpenGL's depth terms ``a = -(far + near) / (far - near)``,
``b = -2 far near / (far - near)``.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import torch

from ..data.format import Annotation
from ..render import Light, PerspectiveCamera, render_mesh
from .scene import OCCLUSION_THRESHOLD, Scene

__all__ = ["ComposeResult", "HeadModelBundle", "compose", "projection_matrix"]

NEAR, FAR = 0.01, 10.0
F = np.diag([1.0, -1.0, -1.0])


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
    """The dataset-style ``P`` of a pinhole camera (see the module docstring)."""
    a = -(FAR + NEAR) / (FAR - NEAR)
    b = -2.0 * FAR * NEAR / (FAR - NEAR)
    return np.array(
        [
            [fx, 0.0, -cx, 0.0],
            [0.0, fy, -(height - cy), 0.0],
            [0.0, 0.0, a, b],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


# ----------------------------------------------------------------- backgrounds
@lru_cache(maxsize=4)
def _photo(name: str) -> np.ndarray:
    """Public-domain images that matplotlib ships (no faces: a face in the background
    would be a second, unannotated head)."""
    import matplotlib
    import matplotlib.cbook
    from PIL import Image

    if name.endswith(".npz"):  # elevation maps, shaded into colour images
        with np.load(matplotlib.cbook.get_sample_data(name, asfileobj=False)) as z:
            dem = np.asarray(
                z["elevation"] if "elevation" in z.files else z[z.files[0]], np.float32
            )
        dem = (dem - dem.min()) / max(float(np.ptp(dem)), 1e-6)
        cmap = matplotlib.colormaps["gist_earth" if "topo" in name else "terrain"]
        return cmap(dem)[..., :3].astype(np.float32)
    with Image.open(matplotlib.cbook.get_sample_data(name, asfileobj=False)) as im:
        return np.asarray(im.convert("RGB"), np.float32) / 255.0


PHOTOS = ("Minduka_Present_Blue_Pack.png", "topobathy.npz", "jacksboro_fault_dem.npz")


def _smooth_noise(rng: np.random.Generator, H: int, W: int, octaves: int = 4) -> np.ndarray:
    out = np.zeros((H, W, 3), np.float32)
    for o in range(octaves):
        n = 2 ** (o + 2)
        grid = rng.uniform(0, 1, (n + 1, n + 1, 3)).astype(np.float32)
        t = torch.from_numpy(grid).permute(2, 0, 1)[None]
        up = torch.nn.functional.interpolate(t, size=(H, W), mode="bicubic", align_corners=True)
        out += up[0].permute(1, 2, 0).numpy() / (2**o)
    out -= out.min()
    return out / max(out.max(), 1e-6)


def background_image(spec: dict[str, Any], H: int, W: int) -> np.ndarray:
    """A procedural or photographic background ``(H, W, 3)`` float32 in [0, 1]."""
    rng = np.random.default_rng(spec["seed"])
    kind = spec["kind"]
    c1, c2 = rng.uniform(0, 1, 3), rng.uniform(0, 1, 3)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    if kind == "gradient":
        ang = rng.uniform(0, 2 * math.pi)
        t = (np.cos(ang) * xx / W + np.sin(ang) * yy / H) * 0.5 + 0.5
        img = c1 * (1 - t[..., None]) + c2 * t[..., None]
    elif kind == "stripes":
        ang, period = rng.uniform(0, math.pi), rng.uniform(8, 60)
        t = np.sin((np.cos(ang) * xx + np.sin(ang) * yy) * 2 * math.pi / period) > 0
        img = np.where(t[..., None], c1, c2)
    elif kind == "checker":
        s = rng.uniform(10, 70)
        t = ((xx // s + yy // s) % 2).astype(bool)
        img = np.where(t[..., None], c1, c2)
    elif kind == "photo":
        photo = _photo(PHOTOS[rng.integers(len(PHOTOS))])
        ph, pw = photo.shape[:2]
        side = int(rng.uniform(0.3, 0.8) * min(ph, pw))
        y0, x0 = rng.integers(0, ph - side + 1), rng.integers(0, pw - side + 1)
        crop = torch.from_numpy(photo[y0 : y0 + side, x0 : x0 + side].copy()).permute(2, 0, 1)[None]
        img = torch.nn.functional.interpolate(crop, size=(H, W), mode="bilinear")[0]
        img = img.permute(1, 2, 0).numpy()
        if rng.uniform() < 0.5:
            img = img[:, ::-1]
    else:
        img = c1 * 0.3 + _smooth_noise(rng, H, W) * 0.7
    img = img * rng.uniform(0.5, 1.1)
    return np.clip(img, 0, 1).astype(np.float32)


# ------------------------------------------------------------------ occluders
def _occluder_mask(
    occ: dict[str, Any], box: tuple[float, float, float, float], H: int, W: int
) -> np.ndarray:
    x, y, w, h = box
    cx = x + w / 2 + occ["centre"][0] * w / 2
    cy = y + h / 2 + occ["centre"][1] * h / 2
    size = occ["size"] * max(w, h)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32) + 0.5
    c, s = math.cos(occ["angle"]), math.sin(occ["angle"])
    u = (xx - cx) * c + (yy - cy) * s
    v = -(xx - cx) * s + (yy - cy) * c
    if occ["kind"] == "bar":
        return (np.abs(u) < size) & (np.abs(v) < size * 0.18)
    if occ["kind"] == "disc":
        return (u**2 + v**2) < (size * 0.45) ** 2
    # hand-like blob: an elliptic palm and four finger capsules
    palm = (u / (size * 0.38)) ** 2 + (v / (size * 0.45)) ** 2 < 1
    mask = palm
    for k in range(4):
        fx = -size * 0.28 + k * size * 0.19
        top, bottom = -size * 0.95, -size * 0.2
        vv = np.clip(v, top, bottom)
        mask |= (u - fx) ** 2 + (v - vv) ** 2 < (size * 0.075) ** 2
    return mask


def _draw_occluders(
    image: np.ndarray, scene: Scene, box: tuple[float, float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    H, W = image.shape[:2]
    total = np.zeros((H, W), bool)
    for occ in scene.occluders:
        m = _occluder_mask(occ, box, H, W)
        rng = np.random.default_rng(occ["texture_seed"])
        shade = occ["color"] * (0.85 + 0.15 * _smooth_noise(rng, H, W, octaves=3))
        if occ["kind"] == "hand":
            shade = scene.skin_tone * (0.8 + 0.2 * _smooth_noise(rng, H, W, octaves=3))
        image = np.where(m[..., None], shade, image)
        total |= m
    return image, total


# --------------------------------------------------------------- degradations
def _degrade(image: np.ndarray, spec: dict[str, float], rng: np.random.Generator) -> np.ndarray:
    from PIL import Image, ImageFilter

    H, W = image.shape[:2]
    pil = Image.fromarray((np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8))
    if "downscale" in spec:
        f = spec["downscale"]
        small = pil.resize((max(1, round(W / f)), max(1, round(H / f))), Image.Resampling.BILINEAR)
        pil = small.resize((W, H), Image.Resampling.BILINEAR)
    if "blur_sigma" in spec:
        pil = pil.filter(ImageFilter.GaussianBlur(spec["blur_sigma"]))
    arr = np.asarray(pil, np.float32) / 255.0
    if "noise_std" in spec:
        arr = arr + rng.normal(0, spec["noise_std"], arr.shape).astype(np.float32)
    pil = Image.fromarray((np.clip(arr, 0, 1) * 255 + 0.5).astype(np.uint8))
    if "jpeg_quality" in spec:
        buf = io.BytesIO()
        pil.save(buf, format="JPEG", quality=int(spec["jpeg_quality"]))
        pil = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
    return np.asarray(pil, np.uint8)


# -------------------------------------------------------------------- compose
def compose(
    scene: Scene, bundle: HeadModelBundle, width: int, height: int, antialias: int = 2
) -> ComposeResult:
    """Render ``scene`` at ``width x height``; return the image, annotation, bbox, attributes."""
    layer = bundle.layer
    dt = torch.float64
    with torch.no_grad():
        out = layer(
            shape=torch.as_tensor(scene.shape, dtype=dt)[None],
            expression=torch.as_tensor(scene.expression, dtype=dt)[None],
            jaw_pose=torch.as_tensor(scene.jaw_pose, dtype=dt)[None],
            eye_pose=torch.as_tensor(scene.eye_pose, dtype=dt)[None],
        )
    verts = out.vertices[0].numpy()
    H, W = height, width
    parts: list[Any] = []
    darken = None
    dress = scene.dressing if bundle.dressing is not None else None
    if dress is not None:
        from .dressing import body_rotation, build_dressing

        rel = body_rotation(scene.rotation_graphics, scene.euler_deg, dress["body"])
        parts, darken = build_dressing(bundle.dressing, verts, dress, rel, scene.skin_tone)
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
    cam_pts = (verts @ R.T + t) @ F.T  # vision frame
    camera = PerspectiveCamera(fx=f, fy=f, cx=cx, cy=cy, width=W, height=H, near=NEAR, far=FAR)
    lights = [
        Light(tuple(lt["direction"]), tuple(lt["color"]), float(lt["intensity"]))
        for lt in scene.lights
    ]
    if scene.style == "portrait" and scene.background["kind"] in (
        "photo",
        "mix",
        "indoor",
        "outdoor",
    ):
        from .photo import photo_background

        bg = photo_background(scene.background, H, W)
    else:
        bg = background_image(scene.background, H, W)
    if dress is not None and bundle.appearance is not None:
        hair = np.asarray(dress["hair"]["color"])
        colors = bundle.appearance(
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
    else:
        colors = bundle.colors(scene.skin_tone, scene.index)
    all_pts, all_faces, all_colors = cam_pts, bundle.faces, colors
    if parts:
        offsets = np.cumsum([len(verts)] + [len(p.vertices) for p in parts])
        all_pts = np.concatenate([cam_pts] + [(p.vertices @ R.T + t) @ F.T for p in parts])
        all_faces = np.concatenate(
            [bundle.faces] + [p.faces + o for p, o in zip(parts, offsets[:-1], strict=True)]
        )
        all_colors = np.concatenate([colors] + [p.colors for p in parts])
    res = render_mesh(
        all_pts,
        all_faces,
        camera,
        vertex_colors=all_colors,
        lights=lights,
        ambient=scene.ambient,
        background=bg,
        antialias=antialias,
    )
    image = res.image
    # head bbox from the projected head vertices, clamped to the image
    px = camera.project(cam_pts[bundle.bbox_vertices])[:, :2]
    x0, y0 = np.clip(px.min(0), 0, [W, H])
    x1, y1 = np.clip(px.max(0), 0, [W, H])
    box = (float(x0), float(y0), float(x1 - x0), float(y1 - y0))
    # occluders, and the fraction of visible face pixels they hide
    fi = res.face_index
    F_head = len(bundle.faces)
    is_face = bundle.face_triangles
    shown = (fi >= 0) & (fi < F_head) & is_face[np.clip(fi, 0, F_head - 1)]
    head_mask = res.mask
    if parts:  # the face pixels the bare head shows, and those the parts hide
        bare = render_mesh(cam_pts, bundle.faces, camera, lights=(), antialias=1)
        fb = bare.face_index
        face_pix = (fb >= 0) & is_face[np.maximum(fb, 0)]
        hidden = face_pix & ~shown
        head_mask = bare.mask
    else:
        face_pix, hidden = shown, np.zeros_like(shown)
    occ_frac = float(hidden.sum() / max(face_pix.sum(), 1))
    if scene.occluders:
        image, occ_mask = _draw_occluders(image, scene, box)
        occ_frac = float(((occ_mask | hidden) & face_pix).sum() / max(face_pix.sum(), 1))
    if scene.photo is not None:
        from .photo import photographic

        image = photographic(image, scene.photo)
    rng = np.random.default_rng((scene.index, 7))
    if scene.degradation:
        final = _degrade(image, scene.degradation, rng)
    else:
        final = (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)
    attributes = dict(scene.attributes)
    attributes["occlusions"] = bool(occ_frac >= OCCLUSION_THRESHOLD)
    ordered: dict[str, Any] = {
        k: attributes[k]
        for k in ("quality", "gender", "expression", "age", "occlusions", "pose", "standard light")
        if k in attributes
    }
    return ComposeResult(
        image=final,
        annotation=Annotation(vertices=verts, model_view=MV, projection=P),
        bbox=box,
        attributes=ordered,
        mask=head_mask,
        occlusion_fraction=occ_frac,
    )
