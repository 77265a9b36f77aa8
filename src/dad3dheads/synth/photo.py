"""Backgrounds that look like photos, and what a camera does to a picture.

Backgrounds (:func:`photo_background`), none with a face in it (a face in the
background would be an unannotated second head):

* **photo**: a random crop of one of the public-domain / permissively
  licensed non-face photos that scikit-image and matplotlib install
  (:data:`PACKAGE_PHOTOS`; never their portraits: ``astronaut``, ``camera``,
  ``grace_hopper``, the LFW subset), flipped, rescaled, colour-shifted;
* **mix**: two such crops blended through a smooth mask;
* **indoor**: a procedural room (walls with a gradient, a floor, a window of
  bright light, frames, shelves, furniture blobs) seen out of focus;
* **outdoor**: a procedural outdoor scene (sky, clouds, a horizon of trees or
  buildings, ground) seen out of focus.

Photographic effects (:func:`photographic`), mild ones applied often as a
real camera does, below the strengths that make a sample ``lq``
(``scene.LQ_MIN``): exposure and gamma, white-balance casts, vignetting,
grey scale, slight defocus, sensor noise, JPEG at moderate quality.
"""

from __future__ import annotations

import io
from functools import lru_cache
from typing import Any

import numpy as np
import torch

from ..errors import InputError

__all__ = ["PACKAGE_PHOTOS", "photo_background", "photographic", "sample_photo_effects"]

#: (package, file) of the installed non-face photos the backgrounds crop
PACKAGE_PHOTOS = (
    ("skimage", "coffee.png"),
    ("skimage", "chelsea.png"),
    ("skimage", "rocket.jpg"),
    ("skimage", "motorcycle_left.png"),
    ("skimage", "motorcycle_right.png"),
    ("skimage", "brick.png"),
    ("skimage", "gravel.png"),
    ("skimage", "grass.png"),
    ("skimage", "coins.png"),
    ("skimage", "hubble_deep_field.jpg"),
    ("skimage", "color.png"),
    ("skimage", "clock_motion.png"),
    ("skimage", "page.png"),
    ("skimage", "ihc.png"),
    ("matplotlib", "Minduka_Present_Blue_Pack.png"),
)


@lru_cache(maxsize=32)
def _package_photo(package: str, name: str) -> np.ndarray:
    from PIL import Image

    if package == "skimage":
        import os

        import skimage.data

        path = os.path.join(os.path.dirname(skimage.data.__file__), name)
    else:
        import matplotlib.cbook

        path = str(matplotlib.cbook.get_sample_data(name, asfileobj=False))
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), np.float32) / 255.0


def _resize(img: np.ndarray, H: int, W: int) -> np.ndarray:
    t = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None]
    out = torch.nn.functional.interpolate(t, size=(H, W), mode="bilinear", align_corners=False)
    return out[0].permute(1, 2, 0).numpy()


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0.3:
        return img
    from PIL import Image, ImageFilter

    u8 = Image.fromarray((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8))
    return np.asarray(u8.filter(ImageFilter.GaussianBlur(sigma)), np.float32) / 255.0


def _photo_crop(rng: np.random.Generator, H: int, W: int) -> np.ndarray:
    pkg, name = PACKAGE_PHOTOS[int(rng.integers(len(PACKAGE_PHOTOS)))]
    photo = _package_photo(pkg, name)
    ph, pw = photo.shape[:2]
    side = int(rng.uniform(0.25, 0.9) * min(ph, pw))
    side = max(side, 8)
    y0, x0 = int(rng.integers(0, ph - side + 1)), int(rng.integers(0, pw - side + 1))
    img = _resize(photo[y0 : y0 + side, x0 : x0 + side], H, W)
    if rng.uniform() < 0.5:
        img = img[:, ::-1]
    gain = rng.uniform(0.6, 1.15, 3) * rng.uniform(0.7, 1.2)
    return np.clip(img * gain, 0, 1)


def _smooth(rng: np.random.Generator, H: int, W: int, cells: int) -> np.ndarray:
    grid = rng.uniform(0, 1, (cells + 1, cells + 1)).astype(np.float32)
    t = torch.from_numpy(grid)[None, None]
    up = torch.nn.functional.interpolate(t, size=(H, W), mode="bicubic", align_corners=True)
    return up[0, 0].numpy()


def _rect(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, rgb: np.ndarray) -> None:
    H, W = img.shape[:2]
    a, b = int(np.clip(y0 * H, 0, H)), int(np.clip(y1 * H, 0, H))
    c, d = int(np.clip(x0 * W, 0, W)), int(np.clip(x1 * W, 0, W))
    img[a:b, c:d] = rgb


def _indoor(rng: np.random.Generator, H: int, W: int) -> np.ndarray:
    wall = rng.uniform(0.35, 0.9, 3) * rng.uniform(0.6, 1.0)
    xx = np.linspace(0, 1, W, dtype=np.float32)[None, :, None]
    img = wall * (0.75 + 0.35 * (1 - np.abs(xx - rng.uniform(0.2, 0.8)))) * np.ones((H, W, 1))
    img = img.astype(np.float32)
    floor = rng.uniform(0.75, 0.95)
    img[int(floor * H) :] = rng.uniform(0.2, 0.6, 3) * rng.uniform(0.5, 1.0)
    for _ in range(int(rng.integers(1, 5))):  # frames, shelves, doors, furniture
        x0, y0 = rng.uniform(-0.1, 0.9), rng.uniform(0.0, 0.9)
        w, h = rng.uniform(0.05, 0.45), rng.uniform(0.03, 0.5)
        _rect(img, x0, y0, x0 + w, y0 + h, rng.uniform(0.05, 0.9, 3))
    if rng.uniform() < 0.5:  # a bright window
        x0, y0 = rng.uniform(-0.2, 0.8), rng.uniform(0.0, 0.4)
        _rect(
            img,
            x0,
            y0,
            x0 + rng.uniform(0.15, 0.5),
            y0 + rng.uniform(0.2, 0.5),
            np.array([0.95, 0.97, 1.0]) * rng.uniform(0.85, 1.0),
        )
    img *= (0.85 + 0.3 * _smooth(rng, H, W, 3))[..., None]
    return np.clip(img, 0, 1)


def _outdoor(rng: np.random.Generator, H: int, W: int) -> np.ndarray:
    yy = np.linspace(0, 1, H, dtype=np.float32)[:, None, None]
    top = np.array([0.35, 0.55, 0.9]) * rng.uniform(0.7, 1.1)
    low = np.array([0.8, 0.85, 0.95]) * rng.uniform(0.8, 1.05)
    if rng.uniform() < 0.3:  # overcast
        top = low = np.full(3, rng.uniform(0.6, 0.9))
    img = (top * (1 - yy) + low * yy) * np.ones((H, W, 1), np.float32)
    clouds = np.clip(_smooth(rng, H, W, 6) * 1.6 - 0.7, 0, 1)[..., None]
    img = img * (1 - 0.6 * clouds) + 0.6 * clouds
    horizon = rng.uniform(0.35, 0.75)
    hx = horizon + 0.12 * (_smooth(rng, 1, W, 8)[0] - 0.5)
    rows = np.arange(H)[:, None] / H
    below = rows > hx[None, :]
    green = np.array([0.15, 0.35, 0.12]) * rng.uniform(0.5, 1.3)
    if rng.uniform() < 0.4:  # buildings instead of trees
        green = rng.uniform(0.3, 0.7, 3)
    texture = (0.6 + 0.8 * _smooth(rng, H, W, 24))[..., None]
    img = np.where(below[..., None], green * texture, img)
    ground = rng.uniform(0.8, 0.95)
    img[int(ground * H) :] = rng.uniform(0.25, 0.55, 3) * texture[int(ground * H) :]
    return np.clip(img, 0, 1).astype(np.float32)


def photo_background(spec: dict[str, Any], H: int, W: int) -> np.ndarray:
    """A photo-like background ``(H, W, 3)`` float32 in [0, 1] (module docstring); ``spec``:
    ``kind`` (photo, mix, indoor, outdoor), ``seed``, ``blur`` (sigma in pixels)."""
    rng = np.random.default_rng(spec["seed"])
    kind = spec["kind"]
    if kind == "photo":
        img = _photo_crop(rng, H, W)
    elif kind == "mix":
        a, b = _photo_crop(rng, H, W), _photo_crop(rng, H, W)
        m = np.clip((_smooth(rng, H, W, 3) - 0.5) * 4 + 0.5, 0, 1)[..., None]
        img = a * m + b * (1 - m)
    elif kind == "indoor":
        img = _indoor(rng, H, W)
    elif kind == "outdoor":
        img = _outdoor(rng, H, W)
    else:
        raise InputError(f"unknown photo background kind {kind!r}")
    return _blur(img.astype(np.float32), float(spec.get("blur", 0.0)))


def sample_photo_effects(rng: np.random.Generator) -> dict[str, Any]:
    """Mild camera effects (all below ``scene.LQ_MIN``), most applied to most samples."""
    out: dict[str, Any] = {
        "exposure": float(2 ** rng.normal(0, 0.3)),
        "gamma": float(rng.uniform(0.85, 1.2)),
        "white_balance": rng.normal(1, 0.05, 3).clip(0.8, 1.2).tolist(),
        "seed": int(rng.integers(1 << 31)),
    }
    if rng.uniform() < 0.3:
        out["vignette"] = float(rng.uniform(0.1, 0.45))
    if rng.uniform() < 0.08:
        out["grey"] = True
    if rng.uniform() < 0.4:
        out["defocus"] = float(rng.uniform(0.4, 1.1))
    if rng.uniform() < 0.6:
        out["noise"] = float(rng.uniform(0.5, 5.0) / 255.0)
    if rng.uniform() < 0.7:
        out["jpeg"] = int(rng.integers(45, 96))
    return out


def photographic(image: np.ndarray, fx: dict[str, Any]) -> np.ndarray:
    """Apply :func:`sample_photo_effects` to an ``(H, W, 3)`` float image in [0, 1]."""
    from PIL import Image

    img = np.clip(image, 0, 1).astype(np.float32)
    H, W = img.shape[:2]
    img = np.clip(img * fx["exposure"], 0, 1) ** fx["gamma"]
    img = img * np.asarray(fx["white_balance"], np.float32)
    if "vignette" in fx:
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r = ((xx - W / 2) ** 2 + (yy - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
        img = img * (1 - fx["vignette"] * r)[..., None]
    if fx.get("grey"):
        img = np.repeat((img @ np.array([0.299, 0.587, 0.114], np.float32))[..., None], 3, 2)
    if "defocus" in fx:
        img = _blur(img, fx["defocus"])
    if "noise" in fx:
        rng = np.random.default_rng(fx["seed"])
        img = img + rng.normal(0, fx["noise"], img.shape).astype(np.float32)
    img = np.clip(img, 0, 1)
    if "jpeg" in fx:
        buf = io.BytesIO()
        Image.fromarray((img * 255 + 0.5).astype(np.uint8)).save(
            buf, format="JPEG", quality=int(fx["jpeg"])
        )
        img = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"), np.float32) / 255.0
    return img
