"""dad3dheads.preprocess.head_crop is the crop sequence its users spelled out before (the
box extended and clamped, the crop transform, the warp), to the bit."""

import numpy as np
import pytest

from dad3dheads.geometry.crop import extend_bbox, head_crop_transform
from dad3dheads.preprocess import EVAL_EXTENSION, crop_image, head_crop


@pytest.mark.parametrize(
    ("box", "extension"),
    [
        ((40.0, 30.0, 50.0, 70.0), (EVAL_EXTENSION,) * 4),  # inside the image
        ((-20.5, 10.25, 60.0, 45.0), (EVAL_EXTENSION,) * 4),  # clamped on the left
        ((100.0, 80.0, 90.0, 90.0), (0.05, 0.14, 0.09, 0.11)),  # a training draw, clamped
        ((5.0, 5.0, 300.0, 260.0), (0.1, 0.1, 0.1, 0.1)),  # larger than the image: shrunk
    ],
)
def test_head_crop_is_the_extend_transform_warp_sequence(box, extension):
    image = np.random.default_rng(3).integers(0, 256, (150, 170, 3), dtype=np.uint8)
    for size in (64, 31):
        crop, transform = head_crop(image, box, size, extension)
        wanted = head_crop_transform(extend_bbox(box, extension, (170, 150)), size)
        assert transform == wanted
        assert crop.dtype == np.float32 and crop.shape == (size, size, 3)
        np.testing.assert_array_equal(crop, crop_image(image, wanted, size))


def test_head_crop_defaults_to_the_evaluation_extension():
    image = np.zeros((40, 40, 3), np.uint8)
    _, T = head_crop(image, (10.0, 10.0, 20.0, 20.0), 32)
    assert T.origin == (8.0, 8.0)  # 10 % of 20 px on each side


def test_a_box_outside_the_image_is_a_named_error():
    from dad3dheads.errors import InputError

    with pytest.raises(InputError, match="does not overlap the 40x30 image"):
        head_crop(np.zeros((30, 40, 3), np.uint8), (100.0, 100.0, 10.0, 10.0), 32)
