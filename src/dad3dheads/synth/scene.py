"""Sampling synthetic scenes whose attributes are true by construction.

Every random choice of a sample comes from ``numpy.random.default_rng((seed,
split, index))``, so a sample does not depend on the worker that made it.

Attribute definitions (the published vocabularies):

* ``pose`` from the sampled head rotation, in the ``dad3d`` Euler convention
  (``docs/conventions.md``): **front** when ``|yaw| <= 25``, ``|pitch| <= 20``
  and ``|roll| <= 20`` degrees; **atypical** when ``|yaw| > 60`` or
  ``|pitch| > 35`` or ``|roll| > 35``; **sided** otherwise.
* ``expression`` true when the strongest expression unit weight, or the jaw
  opening as a fraction of the model's full ``jawOpen`` angle, is at least
  ``EXPRESSION_THRESHOLD`` (0.4); neutral samples stay below 0.15.
* ``occlusions`` true when rendered occluders hide at least
  ``OCCLUSION_THRESHOLD`` (10 %) of the visible face pixels (measured after
  rendering, in :mod:`dad3dheads.synth.compose`).
* ``quality`` **lq** when a degradation (blur, noise, JPEG, down-scaling) of
  at least the strengths in :data:`LQ_MIN` is applied, **hq** when none is.
* ``standard light`` true for soft, mostly frontal white lighting with
  ambient fill; false for hard side / top / back or strongly coloured light.
* ``age`` and ``gender`` are the identity sampler's cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry.euler import euler_to_matrix
from ..geometry.projection import FLIP

__all__ = [
    "EXPRESSION_THRESHOLD",
    "LQ_MIN",
    "OCCLUSION_THRESHOLD",
    "POSE_LIMITS_DEG",
    "STYLES",
    "Scene",
    "pose_category",
    "sample_scene",
]

EXPRESSION_THRESHOLD = 0.4
OCCLUSION_THRESHOLD = 0.10
POSE_LIMITS_DEG = {"front": (25.0, 20.0, 20.0), "atypical": (60.0, 35.0, 35.0)}
LQ_MIN = {"blur_sigma": 1.2, "noise_std": 6.0 / 255.0, "jpeg_quality": 30, "downscale": 2.5}
SPLIT_CODES = {"train": 0, "val": 1, "test": 2}
EXPRESSION_GROUPS = (
    ("mouthSmileLeft", "mouthSmileRight"),
    ("browInnerUp", "browOuterUpLeft", "browOuterUpRight"),
    ("eyeBlinkLeft", "eyeBlinkRight"),
    ("mouthPucker",),
    ("mouthFunnel",),
    ("noseSneerLeft", "noseSneerRight"),
    ("mouthFrownLeft", "mouthFrownRight"),
    ("browDownLeft", "browDownRight"),
    ("cheekPuff",),
    ("mouthStretchLeft", "mouthStretchRight"),
    ("eyeSquintLeft", "eyeSquintRight"),
    ("mouthLeft",),
    ("mouthRight",),
    ("eyeWideLeft", "eyeWideRight"),
    ("mouthRollLower", "mouthRollUpper"),
    ("mouthSmileLeft",),
    ("eyeBlinkRight",),
)


def pose_category(yaw_deg: float, pitch_deg: float, roll_deg: float) -> str:
    """The ``pose`` attribute of a head rotation (``dad3d`` Euler angles, degrees)."""
    a = (abs(yaw_deg), abs(pitch_deg), abs(roll_deg))
    fy, fp, fr = POSE_LIMITS_DEG["front"]
    ay, ap, ar = POSE_LIMITS_DEG["atypical"]
    if a[0] <= fy and a[1] <= fp and a[2] <= fr:
        return "front"
    if a[0] > ay or a[1] > ap or a[2] > ar:
        return "atypical"
    return "sided"


@dataclass
class Scene:
    """All sampled parameters of one synthetic image."""

    index: int
    age: str | None
    gender: str
    shape: np.ndarray
    expression: np.ndarray
    jaw_pose: np.ndarray
    eye_pose: np.ndarray
    euler_deg: tuple[float, float, float]  # dad3d (yaw, pitch, roll)
    rotation_graphics: np.ndarray  # (3, 3): MV[:3, :3]
    distance: float
    offset_xy: tuple[float, float]  # head centre offset, fraction of the image size
    fov_deg: float
    head_fraction: float  # head size / image height
    principal_jitter: tuple[float, float]
    skin_tone: np.ndarray
    standard_light: bool
    lights: list[dict[str, Any]]
    ambient: float
    background: dict[str, Any]
    occluders: list[dict[str, Any]]
    degradation: dict[str, float]
    expression_strength: float
    attributes: dict[str, Any] = field(default_factory=dict)
    style: str = "classic"
    dressing: dict[str, Any] | None = None  # portrait: synth.dressing.sample_dressing
    photo: dict[str, Any] | None = None  # portrait: synth.photo.sample_photo_effects


def _sample_pose(rng: np.random.Generator) -> tuple[str, tuple[float, float, float]]:
    target = rng.choice(["front", "sided", "atypical"], p=[0.4, 0.35, 0.25])
    for _ in range(1000):
        if target == "front":
            yaw, pitch, roll = rng.uniform(-25, 25), rng.uniform(-20, 20), rng.uniform(-15, 15)
        elif target == "sided":
            yaw = rng.uniform(-60, 60)
            pitch, roll = rng.normal(0, 12), rng.normal(0, 10)
        else:
            yaw = rng.uniform(-110, 110)
            pitch, roll = rng.normal(0, 25), rng.normal(0, 20)
        cat = pose_category(yaw, pitch, roll)
        if cat == target:
            return cat, (float(yaw), float(pitch), float(roll))
    raise RuntimeError("pose sampling failed")  # pragma: no cover


def _sample_expression(
    rng: np.random.Generator, names: list[str], jaw_open_angle: float
) -> tuple[np.ndarray, np.ndarray, float]:
    E = len(names)
    expr = np.zeros(E)
    expressive = rng.uniform() < 0.5
    index = {n: i for i, n in enumerate(names)}
    if expressive:
        for group in rng.choice(len(EXPRESSION_GROUPS), size=rng.integers(1, 4), replace=False):
            w = rng.uniform(EXPRESSION_THRESHOLD, 1.0)
            for name in EXPRESSION_GROUPS[group]:
                if name in index:
                    expr[index[name]] = w
        jaw = rng.uniform(0.0, 1.0) if rng.uniform() < 0.5 else rng.uniform(0, 0.15)
        if expr.max(initial=0.0) < EXPRESSION_THRESHOLD:  # e.g. FLAME: no named units
            jaw = rng.uniform(EXPRESSION_THRESHOLD, 1.0)
    else:
        k = rng.integers(0, 3)
        for i in rng.choice(E, size=k, replace=False) if E else []:
            expr[i] = rng.uniform(0, 0.15)
        jaw = rng.uniform(0, 0.1)
    if "jawOpen" in index:
        expr[index["jawOpen"]] = jaw
    jaw_pose = np.array([jaw * jaw_open_angle, rng.normal(0, 0.01), rng.normal(0, 0.01)])
    strength = float(max(expr.max(initial=0.0), jaw))
    return expr, jaw_pose, strength


def _sample_lights(rng: np.random.Generator, standard: bool) -> tuple[list[dict[str, Any]], float]:
    if standard:
        n = rng.integers(1, 3)
        lights = []
        for _ in range(n):
            d = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.1), -1.0])
            c = 1.0 - rng.uniform(0, 0.08, 3)
            lights.append(
                {
                    "direction": d / np.linalg.norm(d),
                    "color": c,
                    "intensity": rng.uniform(0.45, 0.7) / n,
                }
            )
        return lights, float(rng.uniform(0.35, 0.5))
    kind = rng.choice(["side", "top", "back", "colour"])
    if kind == "side":
        d = np.array([rng.choice([-1, 1]) * rng.uniform(0.9, 1.0), rng.uniform(-0.2, 0.2), -0.15])
    elif kind == "top":
        d = np.array([rng.uniform(-0.2, 0.2), -1.0, -rng.uniform(0, 0.3)])
    elif kind == "back":
        d = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.0), rng.uniform(0.3, 1.0)])
    else:
        d = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.5, 0.2), -1.0])
    colour = np.ones(3)
    if kind == "colour" or rng.uniform() < 0.3:
        colour = rng.dirichlet(np.ones(3)) * 2.2
    lights = [
        {
            "direction": d / np.linalg.norm(d),
            "color": np.clip(colour, 0, 1.6),
            "intensity": rng.uniform(0.8, 1.2),
        }
    ]
    return lights, float(rng.uniform(0.03, 0.15))


def _sample_occluders(rng: np.random.Generator) -> list[dict[str, Any]]:
    if rng.uniform() >= 0.35:
        return []
    out = []
    for _ in range(rng.integers(1, 3)):
        kind = rng.choice(["bar", "disc", "hand"])
        out.append(
            {
                "kind": str(kind),
                "centre": rng.uniform(-0.45, 0.45, 2),  # in head-box half sizes
                "size": rng.uniform(0.25, 0.7),
                "angle": rng.uniform(0, math.pi),
                "color": rng.uniform(0.05, 0.95, 3),
                "texture_seed": int(rng.integers(1 << 31)),
            }
        )
    return out


def _sample_degradation(rng: np.random.Generator) -> dict[str, float]:
    if rng.uniform() >= 0.3:
        return {}
    kinds = rng.choice(
        ["blur", "noise", "jpeg", "downscale"], size=rng.integers(1, 3), replace=False
    )
    out: dict[str, float] = {}
    for k in kinds:
        if k == "blur":
            out["blur_sigma"] = rng.uniform(LQ_MIN["blur_sigma"], 3.0)
        elif k == "noise":
            out["noise_std"] = rng.uniform(LQ_MIN["noise_std"], 18.0 / 255.0)
        elif k == "jpeg":
            out["jpeg_quality"] = float(rng.integers(6, int(LQ_MIN["jpeg_quality"]) + 1))
        else:
            out["downscale"] = rng.uniform(LQ_MIN["downscale"], 5.0)
    return out


#: ``dad3d synth --style``: bald heads on procedural backgrounds (the shipped synthetic
#: model's data), or portraits (hair, neck and shoulders, glasses, hats, masks, photo-like
#: backgrounds, camera effects; synth/dressing.py, synth/photo.py)
STYLES = ("classic", "portrait")
_PORTRAIT_BACKGROUNDS = (
    ("photo", 0.3),
    ("mix", 0.1),
    ("indoor", 0.22),
    ("outdoor", 0.18),
    ("noise", 0.1),
    ("gradient", 0.1),
)


def _portrait_occluders(rng: np.random.Generator) -> list[dict[str, Any]]:
    """Hands (mostly) and objects in front of the face, for a quarter of the portraits."""
    if rng.uniform() >= 0.25:
        return []
    out = []
    for _ in range(rng.integers(1, 3)):
        kind = rng.choice(["hand", "bar", "disc"], p=[0.6, 0.25, 0.15])
        out.append(
            {
                "kind": str(kind),
                "centre": rng.uniform(-0.5, 0.5, 2),
                "size": rng.uniform(0.25, 0.6),
                "angle": rng.uniform(0, math.pi),
                "color": rng.uniform(0.05, 0.95, 3),
                "texture_seed": int(rng.integers(1 << 31)),
            }
        )
    return out


def sample_scene(
    seed: int,
    split: str,
    index: int,
    *,
    model_info: dict[str, Any],
    style: str = "classic",
) -> Scene:
    """Sample one scene.

    ``model_info`` carries what the head model offers: ``num_shape``,
    ``expression_names``, ``jaw_open_angle``, and an ``identity`` callable
    ``(rng) -> (shape, age or None, gender)``. ``style`` (:data:`STYLES`):
    a portrait draws everything a classic scene draws, identically, then its
    dressing, background, occluders and camera effects from a generator of
    its own, so the two styles of one seed show the same heads in the same
    poses.

    The steps below keep the draws in their order (identity, expression, eyes, pose,
    camera, light, degradation, background, skin tone, framing, occluders): any change
    would change every later draw of the sample.
    """
    if style not in STYLES:
        raise InputError(f"style must be one of {STYLES}, got {style!r}")
    rng = np.random.default_rng((seed, SPLIT_CODES[split], index))
    shape, age, gender = model_info["identity"](rng)
    expr, jaw_pose, strength = _sample_face_expression(rng, model_info)
    eye = _sample_eye_pose(rng)
    pose_cat, (yaw, pitch, roll) = _sample_pose(rng)
    fov = float(np.exp(rng.uniform(np.log(18.0), np.log(75.0))))
    head_fraction = float(rng.uniform(0.35, 0.7))
    standard = bool(rng.uniform() < 0.6)
    lights, ambient = _sample_lights(rng, standard)
    degradation = _sample_degradation(rng)
    background = {
        "kind": str(rng.choice(["noise", "gradient", "stripes", "checker", "photo"])),
        "seed": int(rng.integers(1 << 31)),
    }
    tone = _sample_skin_tone(rng, model_info["skin_tones"])
    offset_xy = (float(rng.uniform(-0.12, 0.12)), float(rng.uniform(-0.12, 0.12)))
    principal_jitter = (float(rng.normal(0, 0.01)), float(rng.normal(0, 0.01)))
    scene = Scene(
        index=index,
        age=age,
        gender=gender,
        shape=shape,
        expression=expr,
        jaw_pose=jaw_pose,
        eye_pose=eye,
        euler_deg=(yaw, pitch, roll),
        rotation_graphics=_rotation_graphics(yaw, pitch, roll),
        distance=0.0,
        offset_xy=offset_xy,
        fov_deg=fov,
        head_fraction=head_fraction,
        principal_jitter=principal_jitter,
        skin_tone=tone,
        standard_light=standard,
        lights=lights,
        ambient=ambient,
        background=background,
        occluders=_sample_occluders(rng),
        degradation=degradation,
        expression_strength=strength,
    )
    scene.attributes = _attributes(scene, pose_cat)
    if style == "portrait":
        _portrait(scene, np.random.default_rng((seed, SPLIT_CODES[split], index, 1)))
    return scene


def _sample_face_expression(
    rng: np.random.Generator, model_info: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`_sample_expression`, and for a model without named units (FLAME) random leading
    coefficients instead, strong or weak as the strength says."""
    names = list(model_info["expression_names"])
    expr, jaw_pose, strength = _sample_expression(rng, names, model_info["jaw_open_angle"])
    if not names:
        expr = np.zeros(model_info["num_expression"])
        expr[: min(10, len(expr))] = rng.normal(
            0, 1.2 if strength >= EXPRESSION_THRESHOLD else 0.2, min(10, len(expr))
        )
    return expr, jaw_pose, strength


def _sample_eye_pose(rng: np.random.Generator) -> np.ndarray:
    """Both eyes' axis-angle rotations ``(6,)``, without roll about the gaze axis."""
    eye = rng.normal(0, 0.12, 6)
    eye[3:] = eye[:3] + rng.normal(0, 0.01, 3)  # both eyes look roughly the same way
    eye[[2, 5]] = 0.0
    return eye


def _rotation_graphics(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """``MV[:3, :3]``: the rotation of ``dad3d`` Euler angles (degrees), graphics frame."""
    import torch

    R = euler_to_matrix(torch.tensor(np.radians([yaw, pitch, roll])), "dad3d").numpy()
    return FLIP @ R


def _sample_skin_tone(rng: np.random.Generator, tones: Any) -> np.ndarray:
    """One of the model's skin tones, jittered by up to 8 % per channel."""
    tone = tones[rng.integers(len(tones))]
    return np.clip(tone * rng.uniform(0.92, 1.08, 3), 0, 1)


def _attributes(scene: Scene, pose_cat: str) -> dict[str, Any]:
    """The attributes known before rendering; ``occlusions`` is set after rendering
    (``synth/compose.py``) and ``age`` only when the model knows it."""
    attributes: dict[str, Any] = {
        "quality": "lq" if scene.degradation else "hq",
        "gender": scene.gender,
        "expression": bool(scene.expression_strength >= EXPRESSION_THRESHOLD),
        "pose": pose_cat,
        "standard light": scene.standard_light,
    }
    if scene.age is not None:
        attributes["age"] = scene.age
    return attributes


def _portrait(scene: Scene, prng: np.random.Generator) -> None:
    """Make ``scene`` a portrait: dressing, a photo-like background, hands and objects in
    front of the face, camera effects, all from the portrait generator ``prng``."""
    from .dressing import sample_dressing
    from .photo import sample_photo_effects

    scene.style = "portrait"
    scene.dressing = sample_dressing(prng, scene.gender, scene.age)
    kinds, weights = zip(*_PORTRAIT_BACKGROUNDS, strict=True)
    scene.background = {
        "kind": str(prng.choice(kinds, p=weights)),
        "seed": int(prng.integers(1 << 31)),
        "blur": float(prng.uniform(0.0, 3.0)),
    }
    scene.occluders = _portrait_occluders(prng)
    scene.photo = sample_photo_effects(prng)
