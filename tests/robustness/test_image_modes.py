"""``load_rgb`` reads every PIL mode and EXIF orientation exactly as a plain
``ImageOps.exif_transpose`` + ``convert("RGB")`` (16-bit and float by their range)
does, though it copies the decoded image out in strips (issue 24)."""

import numpy as np
import pytest
from PIL import Image, ImageOps

from dad3dheads.data import images
from dad3dheads.data.images import load_rgb

_DEEP = ("I;16", "I;16B", "I;16L", "I;16N", "I", "F")


def _reference(path, orient=True):
    """One full-size conversion: what load_rgb did before it read in strips."""
    with Image.open(path) as stored:
        im = ImageOps.exif_transpose(stored) if orient else stored.copy()
        if im.mode in _DEEP:
            a = np.asarray(im, dtype=np.float64)
            unit = im.mode == "F" and np.nanmax(a, initial=0.0) <= 1.0
            a = a * 255.0 if unit else a / 257.0
            grey = np.clip(np.nan_to_num(a), 0, 255).round().astype(np.uint8)
            return np.repeat(grey[..., None], 3, axis=2)
        return np.asarray(im.convert("RGB"))


def _rgb(h=37, w=53, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def _save(im, path, orientation=None, **kw):
    if orientation is not None:
        exif = Image.Exif()
        exif[0x0112] = orientation
        kw["exif"] = exif
    im.save(path, **kw)
    return path


@pytest.fixture(autouse=True)
def _small_strips(monkeypatch):
    """Strips of a few rows, so that the test images are read in several of them."""
    monkeypatch.setattr(images, "_STRIP_BYTES", 4 * 53 * 5)


@pytest.mark.parametrize("orientation", range(1, 9))
@pytest.mark.parametrize("suffix", [".jpg", ".png", ".tif"])
def test_every_orientation_as_exif_transpose(tmp_path, orientation, suffix):
    path = _save(Image.fromarray(_rgb()), tmp_path / f"o{suffix}", orientation)
    assert np.array_equal(load_rgb(path), _reference(path))
    assert np.array_equal(load_rgb(path, exif_orientation=False), _reference(path, orient=False))


@pytest.mark.parametrize("mode", ["L", "LA", "RGBA", "P", "1", "CMYK", "YCbCr", "I;16"])
def test_every_mode_as_convert(tmp_path, mode):
    src = Image.fromarray(_rgb())
    if mode == "I;16":
        im = Image.fromarray(_rgb()[..., 0].astype(np.uint16) * 250)
    else:
        im = src.convert(mode)
    suffix = {"CMYK": ".jpg", "YCbCr": ".jpg", "1": ".png"}.get(mode, ".tif")
    path = _save(im, tmp_path / f"m{suffix}", orientation=6 if suffix != ".png" else None)
    got = load_rgb(path)
    assert got.dtype == np.uint8 and np.array_equal(got, _reference(path))


def test_float_and_int32_as_before(tmp_path):
    f = np.random.default_rng(1).uniform(0, 1, (37, 53)).astype(np.float32)
    whole = (f * 70000 - 1000).astype(np.int32)
    f[3, 4] = np.nan
    for name, a in (("unit", f), ("deep", f * 60000), ("int", whole)):
        path = _save(Image.fromarray(a), tmp_path / f"{name}.tif", orientation=8)
        assert np.array_equal(load_rgb(path), _reference(path)), name


def test_palette_with_transparency_as_convert(tmp_path):
    im = Image.fromarray(_rgb()).convert("P")
    im.info["transparency"] = 3
    path = _save(im, tmp_path / "t.png", transparency=3)
    assert np.array_equal(load_rgb(path), _reference(path))
