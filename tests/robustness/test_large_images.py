"""Large and broken images (issue 24): a huge photo is detected on a reduced copy and
cropped at full resolution, refusals (decompression bombs, too many pixels, truncated
files) are one named ``ValueError`` per file, and ``predict`` goes on with the others;
the dataset loader and ``predict-dataset`` name the file and the sample."""

import json
import tracemalloc
import warnings

import numpy as np
import pytest
import torch
from PIL import Image

from dad3dheads import preprocess
from dad3dheads.cli.main import main
from dad3dheads.data import images
from dad3dheads.data.images import load_rgb
from dad3dheads.data.torch_dataset import DAD3DHeadsDataset
from dad3dheads.inference import Detection, Predictor, RetinaFaceDetector
from dad3dheads.inference.detector import DETECT_MAX_PIXELS
from dad3dheads.train import DAD3DLightning, load_config
from tests.helpers import SMALL_MODEL


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """An untrained small network saved like a trained one (the pipeline, not accuracy)."""
    torch.manual_seed(0)
    module = DAD3DLightning(load_config(None, SMALL_MODEL).to_dict())
    ckpt = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(ckpt)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.ckpt"
    torch.save(ckpt, path)
    return path


@pytest.fixture
def synth_root(tmp_path):
    from dad3dheads.synth import SynthConfig, synthesize

    root = tmp_path / "d"
    synthesize(root, {"test": 2}, SynthConfig(width=128, height=112, antialias=1), progress=False)
    return root


def _photo(path, w=64, h=48, seed=0):
    a = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    Image.fromarray(a).save(path)
    return path


def test_decompression_bomb_is_a_named_value_error(tmp_path, monkeypatch):
    bomb = _photo(tmp_path / "bomb.png", 120, 100)
    between = _photo(tmp_path / "between.png", 80, 80)
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 5000)  # PIL refuses above 10,000 pixels
    with pytest.raises(ValueError, match=r"bomb\.png: refused as a possible decompression bomb"):
        load_rgb(bomb)
    with warnings.catch_warnings():  # below PIL's error: no DecompressionBombWarning either
        warnings.simplefilter("error")
        assert load_rgb(between).shape == (80, 80, 3)


def test_images_above_the_pixel_limit_are_refused_from_the_header(tmp_path, monkeypatch):
    path = _photo(tmp_path / "huge.png", 150, 140)
    with pytest.raises(ValueError, match=r"huge\.png: 150 x 140 = 21,000 pixels, more than"):
        load_rgb(path, max_pixels=20_000)
    assert load_rgb(path, max_pixels=21_000).shape == (140, 150, 3)
    monkeypatch.setattr(images, "MAX_PIXELS", 20_000)  # the default is read at each call
    with pytest.raises(ValueError, match="MAX_PIXELS"):
        load_rgb(path)
    assert images.MAX_PIXELS < 2 * 89_478_485 + 1  # no more than PIL's own default refusal


def test_predict_reports_refused_files_and_goes_on(tiny_checkpoint, tmp_path, monkeypatch, capsys):
    (tmp_path / "in").mkdir()
    good = _photo(tmp_path / "in" / "good.png")
    bomb = _photo(tmp_path / "in" / "bomb.png", 120, 100)
    big = _photo(tmp_path / "in" / "big.png", 90, 90)
    cut = tmp_path / "in" / "cut.jpg"
    Image.open(good).save(cut, quality=95)
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 5000)
    monkeypatch.setattr(images, "MAX_PIXELS", 8000)
    out = tmp_path / "out"
    argv = ["predict", str(tmp_path / "in"), "--out", str(out), "--no-progress"]
    rc = main([*argv, "--checkpoint", str(tiny_checkpoint), "--bbox", "10,8,30,30"])
    err = capsys.readouterr().err
    assert rc == 1
    lines = [line for line in err.splitlines() if "error" in line]
    assert len(lines) == 3, err  # one line per refused file, no traceback
    assert "Traceback" not in err and "internal error" not in err
    assert any(f"{bomb}: refused as a possible decompression bomb" in line for line in lines)
    assert any(f"{big}: 90 x 90 = 8,100 pixels" in line for line in lines)
    assert any(f"{cut}: cannot read as an image" in line and "truncated" in line for line in lines)
    assert json.loads((out / "good.json").read_text())["size"] == [64, 48]


class _Recorder:
    """A detector that records the images it is given and finds one face."""

    def __init__(self, bbox):
        self.shapes = []
        self.arrays = []
        self.bbox = bbox

    def __call__(self, image):
        self.shapes.append(image.shape)
        self.arrays.append(image)
        x, y, w, h = self.bbox
        kp = np.array([[x + w * 0.3, y + h * 0.4], [x + w * 0.7, y + h * 0.4]] * 2 + [[0, 0]])
        return [Detection(bbox=self.bbox, score=0.9, keypoints=kp)]


def test_large_image_is_detected_reduced_and_cropped_at_full_resolution(
    tiny_checkpoint, monkeypatch
):
    H, W = 2100, 2200  # 4.6 MP: above DETECT_MAX_PIXELS (4.2 MP), so reduced by 2
    image = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    fake = _Recorder((500.0, 400.0, 300.0, 350.0))
    predictor = Predictor.load(
        tiny_checkpoint, detector=fake, flip=False, shift=0, detect_max_pixels=DETECT_MAX_PIXELS
    )
    cropped = []
    crop_image = preprocess.crop_image

    def recording_crop(img, transform, size):
        cropped.append(img.shape)
        return crop_image(img, transform, size)

    monkeypatch.setattr(preprocess, "crop_image", recording_crop)
    res = predictor.predict(image)
    assert fake.shapes == [(H // 2, W // 2, 3)]  # the detector saw the reduced copy
    small = fake.arrays[0]
    want = image[:4, :4].reshape(2, 2, 2, 2, 3).sum(axis=(1, 3)) / 4  # 2 x 2 block means
    assert np.abs(small[:2, :2].astype(float) - want).max() <= 0.5
    (head,) = res.heads
    assert head.bbox == (1000.0, 800.0, 600.0, 700.0)  # in the original's pixels
    assert cropped == [(H, W, 3)]  # the crop came from the full-resolution image
    assert res.size == (W, H)
    # exactly the prediction for that box given in the original's pixels
    given = predictor.predict(image, boxes=[head.bbox])
    np.testing.assert_array_equal(given.heads[0].landmarks_68, head.landmarks_68)
    # a normal-size photo goes to the detector as it is
    normal = np.ascontiguousarray(image[:1000, :1200])
    predictor.predict(normal)
    assert fake.shapes[-1] == normal.shape and np.shares_memory(fake.arrays[-1], normal)


@pytest.mark.parametrize(("shape", "max_pixels", "k"), [((103, 211), 2500, 3), ((64, 70), 1, 67)])
def test_reduction_is_the_rounded_block_mean(shape, max_pixels, k):
    from dad3dheads.inference.detector import reduce_for_detection

    H, W = shape
    a = np.random.default_rng(2).integers(0, 256, (H, W, 3), dtype=np.uint8)
    small, got_k = reduce_for_detection(a, max_pixels)
    h, w = H // k, W // k
    blocks = a[: h * k, : w * k].reshape(h, k, w, k, 3).astype(np.int64)
    want = (blocks.sum(axis=(1, 3)) + k * k // 2) // (k * k)
    assert got_k == k and small.shape[0] * small.shape[1] <= max_pixels
    np.testing.assert_array_equal(small, want)
    assert reduce_for_detection(a, H * W)[0] is a  # small enough: the image itself


def test_retinaface_runs_on_the_reduced_copy_with_little_memory():
    from skimage import data as skdata

    from dad3dheads.inference.detector import reduce_for_detection

    photo = np.asarray(Image.fromarray(skdata.astronaut()).resize((1024, 1024), Image.BICUBIC))
    small, k = reduce_for_detection(photo, 512 * 512)
    assert k == 2 and small.shape == (512, 512, 3)
    ref = RetinaFaceDetector()(small)
    got = RetinaFaceDetector(max_pixels=512 * 512)(photo)
    assert len(got) == len(ref) >= 1
    for g, r in zip(got, ref, strict=True):
        assert g.bbox == tuple(2 * v for v in r.bbox) and g.score == r.score
        np.testing.assert_array_equal(g.keypoints, 2 * r.keypoints)
    x, y, w, _ = got[0].bbox  # the astronaut's face, in the 1024 x 1024 photo's pixels
    assert abs(x - 354) < 30 and abs(y - 112) < 30 and 150 < w < 240
    # a 17.6 MP image: numpy working memory well under the 300 MB that full-size
    # preprocessing takes (int16 and float32 copies of the whole image)
    big = np.zeros((4200, 4200, 3), np.uint8)
    tracemalloc.start()
    try:
        RetinaFaceDetector()(big)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 150e6, f"{peak / 1e6:.0f} MB"


def _sample(root, i=1):
    ds_dir = root / "DAD-3DHeadsDataset"
    split = json.loads((ds_dir / "test" / "test.json").read_text())
    rec = split[i]
    return rec["item_id"], ds_dir / rec["img_path"]


def test_dataset_and_predict_dataset_name_a_truncated_image(tiny_checkpoint, synth_root, capsys):
    item, path = _sample(synth_root)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    module = DAD3DLightning(load_config(None, SMALL_MODEL).to_dict())
    ds = DAD3DHeadsDataset(synth_root, "test", module.assets, image_size=64, targets=False)
    with pytest.raises(ValueError, match=rf"test sample '{item}': .*{path.name}: cannot read"):
        ds[1]
    sub = synth_root.parent / "sub.json"
    argv = ["predict-dataset", "--checkpoint", str(tiny_checkpoint), "--dataset", str(synth_root)]
    assert main([*argv, "--split", "test", "--out", str(sub)]) == 1
    err = capsys.readouterr().err
    assert str(path) in err and item in err and "truncated" in err and "Traceback" not in err
    assert not sub.exists()  # fatal: no partial submission


def test_dataset_reads_stored_pixels_and_sixteen_bit_by_range(synth_root):
    _, path = _sample(synth_root, 0)
    module = DAD3DLightning(load_config(None, SMALL_MODEL).to_dict())
    ds = DAD3DHeadsDataset(synth_root, "test", module.assets, image_size=64, targets=False)
    grey = np.asarray(Image.open(path).convert("L"))
    Image.fromarray(grey).save(path)
    want = ds[0]
    # the same picture as 16-bit grey, stored with an EXIF orientation that a dataset ignores
    deep = Image.fromarray(grey.astype(np.uint16) * 257)
    exif = Image.Exif()
    exif[0x0112] = 6
    deep.save(path, exif=exif)
    assert Image.open(path).mode.startswith("I")
    got = ds[0]
    assert got["image_height"] == want["image_height"]
    torch.testing.assert_close(got["image"], want["image"], rtol=0, atol=0)
    torch.testing.assert_close(got["crop"], want["crop"], rtol=0, atol=0)


def test_overlay_draws_each_head_on_its_window_with_the_full_images_pixels(tiny_checkpoint):
    """The overlay's memory follows the heads, not the photo, and its pixels are those of
    drawing on the whole image."""
    import skimage.data

    from dad3dheads.inference.outputs import _BOX_EDGES, _box_points, overlay_image
    from dad3dheads.render.overlay import draw_landmarks, draw_pose_axes, draw_wireframe

    image = np.ascontiguousarray(np.asarray(skimage.data.astronaut())[:, 40:])
    predictor = Predictor.load(tiny_checkpoint, flip=False, shift=0)
    # one head inside the photo, one running over its left and top edges
    res = predictor.predict(image, boxes=[(177.0, 56.0, 95.0, 120.0), (-30.0, -20.0, 90.0, 110.0)])
    want = image.copy()
    for h in res.heads:
        size = max(h.head_box[2], h.head_box[3])
        want = draw_wireframe(want, h.vertices[:, :2], predictor.faces, (90, 200, 255), 0.18)
        want = draw_wireframe(want, _box_points(h.bbox), _BOX_EDGES, (255, 220, 0), 1.0)
        want = draw_landmarks(want, h.landmarks_68, (0, 255, 0), max(1.5, size / 150))
        want = draw_pose_axes(want, h.rotation_matrix, h.landmarks_68[30], 0.35 * size)
    got = overlay_image(image, res, predictor.faces)
    assert len(res.heads) == 2 and (got != image).any()
    np.testing.assert_array_equal(got, want)


def test_overlay_memory_follows_the_heads_not_the_photo(tiny_checkpoint):
    import tracemalloc

    from dad3dheads.inference.outputs import overlay_image

    image = np.full((3000, 3000, 3), 90, np.uint8)  # 27 MB
    predictor = Predictor.load(tiny_checkpoint, flip=False, shift=0)
    res = predictor.predict(image, boxes=[(1400.0, 1400.0, 150.0, 180.0)])
    tracemalloc.start()
    out = overlay_image(image, res, predictor.faces)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert (out != image).any()
    # its own copy of the photo and a little more (drawing on the whole photo in float64
    # took 8 bytes per value: over 200 MB here)
    assert peak < 1.5 * image.nbytes, f"overlay peak {peak / 1e6:.0f} MB"
