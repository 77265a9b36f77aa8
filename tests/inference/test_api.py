"""The Python API (issue 39): ``from dad3dheads import Predictor``, presets by name, images
as paths / PIL / arrays, ``device=``, a user's detector, threads."""

import subprocess
import sys
import threading

import numpy as np
import pytest
import torch
from PIL import Image

from dad3dheads.errors import InputError
from dad3dheads.inference import Predictor
from dad3dheads.inference.detector import Detection, FaceDetector
from dad3dheads.inference.predictor import resolve_device


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    """A smooth random RGB picture (no face: boxes are given) and its file."""
    rng = np.random.default_rng(3)
    small = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
    image = np.asarray(Image.fromarray(small).resize((160, 120), Image.BILINEAR))
    path = tmp_path_factory.mktemp("api") / "photo.png"
    Image.fromarray(image).save(path)
    return image, path


@pytest.fixture(scope="module")
def predictor(tiny_checkpoint):
    return Predictor.load(tiny_checkpoint, backend="torch", flip=False, shift=0)


BOX = [(40.0, 30.0, 70.0, 80.0)]


def _same(a, b):
    assert len(a) == len(b)
    for h, g in zip(a, b, strict=True):
        np.testing.assert_array_equal(h.landmarks_68, g.landmarks_68)
        np.testing.assert_array_equal(h.rotation_matrix, g.rotation_matrix)
        np.testing.assert_array_equal(h.mesh_vertices, g.mesh_vertices)


def test_the_root_exports_the_predictor_and_imports_no_torch():
    import dad3dheads
    import dad3dheads.inference.predictor as module

    assert dad3dheads.Predictor is module.Predictor
    assert {"Predictor", "HeadPrediction", "FaceDetector"} <= set(dir(dad3dheads))
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        _ = dad3dheads.Nope
    code = (
        "import sys, dad3dheads; "
        "print(sorted(m for m in ('torch', 'numpy', 'onnxruntime') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_an_image_is_a_path_a_pil_image_or_an_array_with_the_same_result(predictor, photo):
    image, path = photo
    want = predictor(image, BOX)
    assert len(want) == 1 and want[0].landmarks_68.shape == (68, 2)
    _same(predictor(path, BOX), want)
    _same(predictor(str(path), BOX), want)
    _same(predictor(Image.open(path), BOX), want)
    _same(predictor(image.astype(np.float32) / 255.0, BOX), want)  # float in [0, 1]
    assert predictor.predict(path, BOX).image == str(path)
    assert predictor.predict(image, BOX).image == ""


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.full((20, 20, 3), 200.0), "must hold values in \\[0, 1\\] \\(got 200 to 200"),
        (np.full((20, 20, 3), -0.1), "must hold values in \\[0, 1\\]"),
        (np.full((20, 20, 3), np.nan), "no finite value, and NaN or infinity"),
        (np.zeros((20, 20, 3), np.uint16), "uint8 image \\(0-255\\) or a float one"),
        (np.zeros((20, 20, 2), np.uint8), "expected an \\(H, W, 3\\) RGB image array"),
        ([[1, 2, 3]], "expected an image: a path, a PIL image"),
    ],
)
def test_an_image_that_is_not_uint8_or_a_float_in_0_1_is_refused(predictor, bad, message):
    with pytest.raises(InputError, match=message):
        predictor(bad, BOX)


def test_load_fast_means_predict_fast_and_load_default_means_predict(tiny_checkpoint, monkeypatch):
    """The presets are the CLI's settings for ``--fast`` and for no flag (the shipped
    model files replaced by the tiny checkpoint, the backend by torch: no export)."""
    from dad3dheads.cli._backend_args import backend_settings, checkpoint_for
    from dad3dheads.cli.main import build_parser
    from dad3dheads.inference.default_model import model_checkpoint
    from dad3dheads.model import checkpoint

    loaded = []
    real = checkpoint.load_model

    def load_model(path, *args, **kwargs):
        loaded.append(path)
        return real(tiny_checkpoint)

    monkeypatch.setattr(checkpoint, "load_model", load_model)
    for name, flags in (("fast", ["--fast"]), ("default", []), (None, [])):
        args = build_parser().parse_args(["predict", "x.jpg", "--out", "o", *flags])
        cli = backend_settings(args)
        p = Predictor.load(name, backend="torch")
        assert loaded.pop() == model_checkpoint(checkpoint_for(args) or "default")
        assert (p.flip, p.zooms, p.shift) == (cli["flip"], tuple(cli["zooms"]), cli["shift"])
        assert p.detect_max_pixels == cli.get("detect_max_pixels", 512 * 512)
    assert Predictor.load("fast", backend="torch", flip=True).flip  # a setting wins
    # a path (and any other shipped name) is a model with the default settings
    p = Predictor.load(tiny_checkpoint, backend="torch")
    assert (p.flip, p.detect_max_pixels) == (True, 512 * 512)


def test_device_cpu_runs_and_a_cuda_request_without_cuda_is_a_clear_error(
    tiny_checkpoint, predictor, photo, monkeypatch
):
    image, _ = photo
    p = Predictor.load(tiny_checkpoint, backend="torch", flip=False, shift=0, device="cpu")
    assert p.device == torch.device("cpu")
    assert next(p.model.parameters()).device.type == "cpu"
    _same(p(image, BOX), predictor(image, BOX))
    with pytest.raises(InputError, match="device must be 'auto', 'cpu', 'cuda' or 'cuda:N'"):
        resolve_device("gpu")
    with pytest.raises(InputError, match="device must be"):
        resolve_device("mps")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    for name in ("cuda", "cuda:1"):
        with pytest.raises(InputError, match=f"device '{name}': torch sees no CUDA device"):
            Predictor.load(tiny_checkpoint, device=name)
    # with CUDA (pretended): auto takes it unless the backend is ONNX (the CPU only), and
    # the ONNX backend on CUDA, or a device beyond the count, is refused before any work
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("auto") == torch.device("cuda")
    assert resolve_device("auto", "onnx") == torch.device("cpu")
    with pytest.raises(InputError, match="sees 1 CUDA device"):
        resolve_device("cuda:1")
    with pytest.raises(InputError, match="the ONNX backend runs on the CPU only"):
        Predictor.load(tiny_checkpoint, device="cuda", backend="onnx")


class BoxDetector:
    """A user's detector: plain ``(x, y, w, h[, score])`` boxes, no Detection objects."""

    def __init__(self, boxes):
        self.boxes = boxes
        self.seen = []

    def __call__(self, image):
        self.seen.append(image.shape)
        return self.boxes


def test_a_users_detector_returning_boxes_is_used(tiny_checkpoint, predictor, photo):
    image, _ = photo
    user = BoxDetector([(40, 30, 70, 80, 0.9)])
    assert isinstance(user, FaceDetector)
    p = Predictor.load(tiny_checkpoint, backend="torch", flip=False, shift=0, detector=user)
    (head,) = p(image)
    assert user.seen == [image.shape] and head.score == 0.9
    assert head.bbox == BOX[0]
    _same([head], predictor(image, BOX))  # the same as that box given
    assert p.detect(image) == [Detection(BOX[0], 0.9)]
    p._detector = BoxDetector([(40, 30, 70, 80)])  # no score: 1.0
    assert p(image)[0].score == 1.0
    p._detector = BoxDetector([(40, 30, -5, 80)])
    with pytest.raises(InputError, match=r"BoxDetector returned .* positive width and height"):
        p(image)
    p._detector = BoxDetector(["face"])
    with pytest.raises(InputError, match="expected a Detection or an \\(x, y, w, h\\) box"):
        p(image)
    with pytest.raises(InputError, match="detector must be callable"):
        Predictor.load(tiny_checkpoint, backend="torch", detector="retinaface")


def test_a_focal_length_per_call_is_the_predictors_own(tiny_view_checkpoint, photo):
    image, _ = photo
    plain = Predictor.load(tiny_view_checkpoint, backend="torch", flip=False, shift=0)
    known = Predictor.load(
        tiny_view_checkpoint, backend="torch", flip=False, shift=0, focal_length=300.0
    )
    (a,) = plain(image, BOX, focal_length=300.0)
    (b,) = known(image, BOX)
    assert a.focal_length == b.focal_length == 300.0
    np.testing.assert_array_equal(a.rotation_matrix, b.rotation_matrix)
    assert plain.focal_length is None  # the call's only
    with pytest.raises(InputError, match="focal_length must be a positive number"):
        plain(image, BOX, focal_length=-1.0)


def test_one_predictor_serves_several_threads_with_the_results_of_one(predictor, photo):
    image, _ = photo
    want = predictor(image, BOX)
    before = torch.get_num_threads()
    got: list = []
    errors: list = []

    def work():
        try:
            for _ in range(3):
                got.append(predictor(image, BOX))
        except Exception as exc:  # pragma: no cover - the assertion below says it
            errors.append(exc)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(got) == 9
    for heads in got:
        _same(heads, want)
    assert torch.get_num_threads() == before


def test_the_cuda_paths_move_back_to_the_cpu_is_exact(predictor, photo):
    """On CUDA the network's result is moved to the CPU before the outputs are made
    (``_on_cpu``): every tensor, the parameters' included, the same values (checked here
    on the CPU, where it runs on a result as it is; no GPU in the test machines)."""
    from dad3dheads.inference.predictor import _on_cpu
    from dad3dheads.inference.tta import infer

    x = torch.rand(2, 3, predictor.size, predictor.size)
    crop = torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.0]] * 2, dtype=torch.float64)
    res = infer(predictor.model, x, crop, torch.tensor([[64.0, 64.0]] * 2))
    moved = _on_cpu(res)
    assert type(moved) is type(res) and type(moved.params) is type(res.params)
    for name, value in vars(res).items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(getattr(moved, name), value), name
    assert torch.equal(moved.params.shape, res.params.shape)


def test_the_parsers_for_choices_are_the_librarys_benchmarks():
    from dad3dheads.cli.main import build_parser
    from dad3dheads.inference.evaluation import BENCHMARKS

    (action,) = [
        a
        for a in build_parser()._subparsers._group_actions[0].choices["predict"]._actions
        if a.dest == "benchmark_for"
    ]
    assert tuple(action.choices) == BENCHMARKS
