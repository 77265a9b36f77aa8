"""Photos are read as displayed (issue 24): EXIF orientation applied, 16-bit images
converted by their range instead of clipped to white."""

import numpy as np
import pytest
from PIL import Image

from dad3dheads.data.images import load_rgb
from dad3dheads.inference.batch import read_image


def _marked(h=40, w=60):
    """An upright image with a red block at the top-left corner."""
    a = np.full((h, w, 3), 200, np.uint8)
    a[:10, :15] = (255, 0, 0)
    return a


def test_exif_orientation_6_is_turned_upright(tmp_path):
    upright = _marked()
    # orientation 6: the stored pixels must be turned 90 deg clockwise to display;
    # so store the upright image turned 90 deg counter-clockwise
    stored = Image.fromarray(np.rot90(upright, 1).copy())
    exif = Image.Exif()
    exif[0x0112] = 6
    path = tmp_path / "phone.jpg"
    stored.save(path, exif=exif, quality=95)
    got = load_rgb(path)
    assert got.shape == upright.shape  # 40 x 60 as displayed, not 60 x 40 as stored
    assert got[:10, :15, 0].mean() > 200 and got[:10, :15, 1].mean() < 60  # red at top-left
    assert np.array_equal(read_image(path), got)  # what predict reads


@pytest.mark.parametrize("suffix", [".png", ".tif"])
def test_sixteen_bit_grey_is_scaled_not_clipped(tmp_path, suffix):
    ramp = np.linspace(0, 65535, 64 * 32).reshape(32, 64).astype(np.uint16)
    path = tmp_path / f"deep{suffix}"
    Image.fromarray(ramp).save(path)
    got = load_rgb(path)
    assert got.shape == (32, 64, 3) and got.dtype == np.uint8
    want = np.round(ramp / 257.0)
    assert np.abs(got[..., 0].astype(float) - want).max() <= 1
    assert got.min() == 0 and got.max() == 255 and (got < 250).mean() > 0.9  # not all white


def test_float_images_in_unit_range(tmp_path):
    a = np.linspace(0, 1, 100, dtype=np.float32).reshape(10, 10)
    path = tmp_path / "f.tif"
    Image.fromarray(a, mode="F").save(path)
    got = load_rgb(path)
    assert got.max() == 255 and got.min() == 0


def test_not_an_image_names_the_file(tmp_path):
    bad = tmp_path / "notes.jpg"
    bad.write_text("hello")
    with pytest.raises(ValueError, match=r"notes\.jpg: cannot read as an image"):
        load_rgb(bad)
