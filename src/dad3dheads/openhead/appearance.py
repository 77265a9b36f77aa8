"""Procedural skin appearance for the open head model.

MakeHuman ships no colour skin texture, so colour is made from a skin tone,
the MPFB region masks stored per vertex in the model (lips, eyelids), a brow
band derived from the brow landmarks, and smooth noise. Usable per vertex
(:func:`vertex_colors`) by any renderer; UVs (``extras['uv']``,
``extras['faces_uv']``) are in the model for texture-space use.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..headmodel.assets import assets_from_model
from ..headmodel.model import HeadModelData

__all__ = ["SKIN_TONES", "vertex_colors"]

#: linear-ish sRGB skin tones from light to dark (Fitzpatrick-like I..VI)
SKIN_TONES = np.array(
    [
        [0.96, 0.82, 0.73],
        [0.90, 0.73, 0.62],
        [0.80, 0.62, 0.49],
        [0.66, 0.48, 0.36],
        [0.50, 0.35, 0.25],
        [0.34, 0.23, 0.17],
    ]
)


def _brow_band(data: HeadModelData) -> np.ndarray:
    assets = assets_from_model(data)
    import torch

    lmk = assets.landmarks68(torch.as_tensor(data.v_template)[None])[0].numpy()
    brows = lmk[17:27]
    v = data.v_template
    d = np.full(len(v), np.inf)
    for side in (brows[:5], brows[5:]):
        for a, b in itertools.pairwise(side):
            ab = b - a
            t = np.clip(((v - a) @ ab) / (ab @ ab), 0, 1)
            d = np.minimum(d, np.linalg.norm(v - (a + t[:, None] * ab), axis=1))
    return np.clip(1.0 - d / 0.006, 0.0, 1.0)


def vertex_colors(
    data: HeadModelData, tone: int | np.ndarray = 2, seed: int = 0, noise: float = 0.04
) -> np.ndarray:
    """``(V, 3)`` RGB in [0, 1] for the model's vertices.

    Args:
        data: the open head model (needs its ``appearance:*`` extras).
        tone: an index into :data:`SKIN_TONES` or an RGB triple.
        seed: noise seed.
        noise: amplitude of the smooth multiplicative noise.
    """
    if "appearance:lips" not in data.extras:
        raise ValueError(f"{data.name} carries no appearance masks (appearance:lips)")
    base = SKIN_TONES[tone] if np.ndim(tone) == 0 else np.asarray(tone, dtype=np.float64)
    V = data.num_vertices

    # the MPFB masks carry faint halos: keep their cores
    def core(name: str) -> np.ndarray:
        m = np.asarray(data.extras[f"appearance:{name}"], np.float64)
        return np.clip((m - 0.4) / 0.4, 0.0, 1.0)[:, None]

    lips, lids = core("lips"), core("eyelids")
    brow = _brow_band(data)[:, None]
    rng = np.random.default_rng(seed)
    # smooth noise: a few random sinusoids over space
    v = data.v_template
    k = rng.normal(size=(6, 3)) * 60.0
    phase = rng.uniform(0, 2 * np.pi, size=6)
    n = np.sin(v @ k.T + phase).mean(1, keepdims=True)
    col = base * (1.0 + noise * n)
    col = col * (1 - lips) + lips * (base * np.array([0.95, 0.62, 0.62]))
    col = col * (1 - 0.3 * lids) + 0.3 * lids * (base * 0.85)
    col = col * (1 - 0.8 * brow) + 0.8 * brow * (base * 0.35)
    iris_rgb = np.array([[0.33, 0.22, 0.12], [0.25, 0.38, 0.52], [0.30, 0.36, 0.20]])
    iris_col = iris_rgb[rng.integers(len(iris_rgb))]
    for key in ("vertex_set:left_eyeball", "vertex_set:right_eyeball"):
        if key not in data.extras:
            continue
        ball = np.asarray(data.extras[key])
        pole = v[ball][np.argmax(v[ball, 2])]
        r = np.linalg.norm(v[ball, :2] - pole[:2], axis=1)
        front = v[ball, 2] > pole[2] - 0.006
        col[ball] = 0.92
        col[ball[front & (r < 0.0058)]] = iris_col
        col[ball[front & (r < 0.0025)]] = 0.05
    inner = np.zeros(V, bool)
    for key in ("vertex_set:mouth_cavity", "vertex_set:eye_cavities"):
        if key in data.extras:
            inner[np.asarray(data.extras[key])] = True
    col[inner] = base * 0.45
    return np.clip(col, 0.0, 1.0)
