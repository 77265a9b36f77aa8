"""The ONNX export and backend (issue 28): the shipped model exported once, then the ONNX
path against the torch path on the astronaut photo, output by output, with and without
test-time views; the metadata contract; files that are not ours refused by name."""

from __future__ import annotations

import contextlib
import io
import json
import shutil

import numpy as np
import pytest
import torch

from dad3dheads.cli.main import main
from dad3dheads.errors import InputError
from dad3dheads.model.onnx_export import export_opset

pytest.importorskip("onnx")
pytest.importorskip("onnxscript")

#: the issue's tolerances: points in pixels, rotations element-wise
PX_TOL = 1e-4
ROT_TOL = 1e-5


@pytest.fixture(scope="module")
def model():
    from dad3dheads.inference.default_model import resolve_checkpoint
    from dad3dheads.model.checkpoint import load_model

    return load_model(resolve_checkpoint(None))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """``dad3d export onnx`` of the shipped model (dynamic batch): its path."""
    out = tmp_path_factory.mktemp("onnx") / "model.onnx"
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        rc = main(["export", "onnx", "--out", str(out)])
    assert rc == 0 and out.is_file()
    assert text.getvalue().startswith(f"wrote {out} (") and "batch dynamic" in text.getvalue()
    return out


@pytest.fixture(scope="module")
def astronaut():
    import skimage.data

    return skimage.data.astronaut()


def _max_differences(a, b) -> dict[str, float]:
    """Per output of two HeadPredictions, the largest absolute difference."""
    diffs = {}
    for name in (
        "landmarks_68",
        "landmarks_191",
        "landmarks_445",
        "vertices",
        "mesh_vertices",
        "rotation_matrix",
        "rotation_view",
    ):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            diffs[name] = float(np.abs(np.asarray(x) - np.asarray(y)).max())
    diffs["translation"] = float(np.abs(np.subtract(a.translation, b.translation)).max())
    diffs["scale"] = abs(a.scale - b.scale)
    diffs["euler_deg"] = max(abs(a.euler_deg[k] - b.euler_deg[k]) for k in a.euler_deg)
    diffs["focal_rel"] = abs(a.focal_length - b.focal_length) / a.focal_length
    for key in a.params:
        diffs[f"params.{key}"] = float(np.abs(np.subtract(a.params[key], b.params[key])).max())
    return diffs


@pytest.mark.parametrize(
    "views",
    [
        {},  # predict's default: mirror x 5 shifts, ten views as one ONNX batch
        {"flip": False, "shift": 0.0},  # one pass
        {"zooms": (0.9, 1.1), "shift": 0.0},  # zooms and the mirror
    ],
    ids=["flip+shifts", "one-pass", "zooms+flip"],
)
def test_onnx_backend_matches_torch_on_the_astronaut(model, exported, astronaut, views):
    from dad3dheads.inference import Predictor

    torch_pred = Predictor(model, **views).predict(astronaut)
    onnx_pred = Predictor(model, backend="onnx", onnx=exported, **views).predict(astronaut)
    assert len(torch_pred.heads) == len(onnx_pred.heads) == 1
    a, b = torch_pred.heads[0], onnx_pred.heads[0]
    assert (a.bbox, a.score, a.head_box, a.crop) == (b.bbox, b.score, b.head_box, b.crop)
    d = _max_differences(a, b)
    print("max |torch - onnx|:", json.dumps({k: f"{v:.2e}" for k, v in d.items()}))
    for name in ("landmarks_68", "landmarks_191", "vertices"):
        assert d[name] <= PX_TOL, (name, d[name])
    for name in ("rotation_matrix", "rotation_view"):
        assert d[name] <= ROT_TOL, (name, d[name])
    assert d["mesh_vertices"] <= 1e-6 and d["translation"] <= 1e-6 and d["scale"] <= 1e-5
    assert d["euler_deg"] <= 1e-3 and d["focal_rel"] <= 1e-6
    assert max(v for k, v in d.items() if k.startswith("params.")) <= 1e-5


def _astronaut_crops(image) -> torch.Tensor:
    """Three normalised crops of the astronaut's head: as predict makes it, mirrored, and
    moved down 5 px (a batch of 3, not the batch the graph was traced with)."""
    from dad3dheads.geometry.crop import extend_bbox, head_crop_transform
    from dad3dheads.inference.detector import face_to_head_box
    from dad3dheads.preprocess import EVAL_EXTENSION, crop_image, normalize_images

    box = extend_bbox(face_to_head_box((177, 56, 95, 120)), (EVAL_EXTENSION,) * 4, (512, 512))
    c = crop_image(image, head_crop_transform(box, 128), 128)
    batch = np.stack([c, c[:, ::-1], np.roll(c, 5, axis=0)])
    return normalize_images(torch.from_numpy(batch.copy()).permute(0, 3, 1, 2))


def test_graph_outputs_are_the_torch_pass_and_its_one_view_pose(
    model, exported, astronaut, monkeypatch
):
    """Every output of the file against the torch network on the same crops: the Pass,
    and the one-view pose into the crop that infer makes."""
    from dad3dheads.geometry.crop import CropBatch, CropTransform
    from dad3dheads.inference.onnx_backend import OnnxNetwork
    from dad3dheads.inference.tta import infer
    from dad3dheads.model.onnx_export import OnnxGraph

    x = _astronaut_crops(astronaut)
    net = OnnxNetwork(model, exported)
    outs = net.run_array(x.numpy())
    with torch.no_grad():
        p = model.run(x)
        graph = dict(zip(net.output_names, OnnxGraph(model)(x), strict=True))
        crops = CropBatch.stack([CropTransform((0.0, 0.0), 1.0, (0.0, 0.0), (128, 128))] * 3)
        one = infer(model, x, crops, torch.full((3, 2), 128.0, dtype=torch.float64))
    # the graph module is the torch path (its unchunked skinning included), bit for bit
    assert torch.equal(graph["vertices"], p.vertices)
    assert torch.equal(graph["rotation"], p.rotation) and torch.equal(graph["params"], p.out.params)
    reference = {
        "params": p.out.params,
        "vertices": p.vertices,
        "crop_vertices": one.crop_points,
        "landmarks_68": one.landmarks,
        "landmarks_head": p.landmarks,
        "rotation": p.rotation,
        "translation": p.translation,
        "factor": p.factor,
        "anchor": p.anchor,
        "log_focal": p.log_focal,
    }
    assert set(outs) == set(reference)
    for name, ref in reference.items():
        assert ref is not None
        if name in ("crop_vertices", "landmarks_68", "landmarks_head"):  # crop pixels
            np.testing.assert_allclose(outs[name], ref.numpy(), atol=PX_TOL, rtol=0, err_msg=name)
        else:  # float32 rounding of the network's outputs
            np.testing.assert_allclose(outs[name], ref.numpy(), atol=1e-5, rtol=1e-5, err_msg=name)
    # a graph of fixed batch is run in pieces, the last one padded; a dynamic one in pieces
    # of at most MAX_RUN_BATCH: the same outputs
    from dad3dheads.inference import onnx_backend

    net.batch = 2
    pieces = net.run_array(x.numpy())
    net.batch = None
    monkeypatch.setattr(onnx_backend, "MAX_RUN_BATCH", 2)
    chunks = net.run_array(x.numpy())
    for name in outs:
        np.testing.assert_allclose(pieces[name], outs[name], atol=1e-5, rtol=0)
        np.testing.assert_allclose(chunks[name], outs[name], atol=1e-5, rtol=0)


def test_metadata_holds_the_preprocessing_contract(model, exported):
    import onnxruntime as ort

    from dad3dheads.inference.onnx_backend import read_metadata
    from dad3dheads.model.onnx_export import weights_sha256
    from dad3dheads.preprocess import IMAGENET_MEAN, IMAGENET_STD

    session = ort.InferenceSession(str(exported), providers=["CPUExecutionProvider"])
    meta = read_metadata(session, exported)
    spec = json.loads(meta["input"])
    assert spec["size"] == 128 and spec["layout"] == "NCHW" and spec["channels"] == "RGB"
    assert tuple(spec["mean"]) == IMAGENET_MEAN and tuple(spec["std"]) == IMAGENET_STD
    crop = json.loads(meta["crop"])
    assert crop["extension_per_side"] == 0.1 and crop["head_box_from_face_box"]["scale"]
    assert meta["head_model"] == "open" and meta["head_model_sha256"] == model.head_model_hash
    assert meta["weights_sha256"] == weights_sha256(model) and meta["batch"] == "dynamic"
    assert json.loads(meta["parameter_layout"])[0] == ["shape", 120]
    assert set(json.loads(meta["outputs"])) == {o.name for o in session.get_outputs()}
    assert session.get_inputs()[0].shape[1:] == [3, 128, 128]


def test_files_that_are_not_our_export_are_refused_by_name(model, exported, tmp_path):
    import onnx
    from onnx import TensorProto, helper

    from dad3dheads.inference.onnx_backend import OnnxNetwork

    foreign = tmp_path / "foreign.onnx"
    graph = helper.make_graph(
        [helper.make_node("Identity", ["images"], ["params"])],
        "g",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 128, 128])],
        [helper.make_tensor_value_info("params", TensorProto.FLOAT, [1, 3, 128, 128])],
    )
    # helper.make_model stamps onnx's own newest opset, which onnxruntime may not run yet
    # (onnx 1.24: opset 29, onnxruntime 1.32: up to 28): stamp one the runtime runs
    ops = [helper.make_opsetid("", export_opset())]
    model_proto = helper.make_model(
        graph, opset_imports=ops, ir_version=helper.find_min_ir_version_for(ops)
    )
    onnx.save(model_proto, foreign)
    with pytest.raises(InputError, match=r"foreign\.onnx: not a dad3dheads ONNX export"):
        OnnxNetwork(model, foreign)
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    with pytest.raises(InputError, match=r"garbage\.onnx: not a readable ONNX model"):
        OnnxNetwork(model, garbage)
    with pytest.raises(InputError, match=r"missing\.onnx: ONNX file not found"):
        OnnxNetwork(model, tmp_path / "missing.onnx")
    # our format, but exported from other weights
    other = tmp_path / "other.onnx"
    proto = onnx.load(str(exported))
    for entry in proto.metadata_props:
        if entry.key == "dad3d.weights_sha256":
            entry.value = "0" * 64
    onnx.save(proto, str(other))
    with pytest.raises(InputError, match=r"other\.onnx: exported from other weights"):
        OnnxNetwork(model, other)
    # our format, its metadata damaged
    for entry in proto.metadata_props:
        if entry.key == "dad3d.parameter_layout":
            entry.value = "[not json"
    onnx.save(proto, str(other))
    with pytest.raises(InputError, match=r"dad3d\.parameter_layout is missing or not JSON"):
        OnnxNetwork(model, other)


def test_the_export_opset_is_one_the_installed_runtime_runs(exported, monkeypatch):
    import onnx

    from dad3dheads.model import onnx_export

    opset = export_opset()
    assert onnx_export.MIN_OPSET <= opset <= onnx_export.OPSET
    assert onnx_export.runtime_runs_opset(opset)
    written = {o.domain: o.version for o in onnx.load(exported).opset_import}
    assert written[""] == opset
    # an onnxruntime that runs only older opsets: the newest it runs, or a clear refusal
    monkeypatch.setattr(onnx_export, "OPSET", 21)
    monkeypatch.setattr(onnx_export, "runtime_max_opset", lambda: 19)
    assert export_opset() == 19
    monkeypatch.setattr(onnx_export, "runtime_max_opset", lambda: 40)
    assert export_opset() == 21
    monkeypatch.setattr(onnx_export, "runtime_max_opset", lambda: onnx_export.MIN_OPSET - 1)
    with pytest.raises(InputError, match=r"onnxruntime .* runs no ONNX opset from 18 on"):
        export_opset()


def test_the_runtime_probe_finds_what_onnxruntime_refuses():
    from onnx import defs

    from dad3dheads.model import onnx_export

    newest = onnx_export.runtime_max_opset()
    assert onnx_export.runtime_runs_opset(newest)
    if newest < defs.onnx_opset_version():  # onnx knows an opset the runtime does not run
        assert not onnx_export.runtime_runs_opset(newest + 1)


def test_cached_export_says_how_to_go_on_and_reuses_the_file(
    model, exported, tmp_path, monkeypatch, capsys
):
    from dad3dheads.inference import onnx_backend

    def fail(*args, **kwargs):
        raise InputError("exporting to ONNX needs the packages onnx and onnxscript")

    monkeypatch.setattr(onnx_backend, "export_onnx", fail)
    with pytest.raises(InputError, match=r"onnxscript.*--backend torch.*--onnx FILE"):
        onnx_backend.cached_export(model, tmp_path)
    path = onnx_backend.cache_path(model, tmp_path)
    # issue 37: the first run says, in one line on stderr, what it does and where
    (line,) = capsys.readouterr().err.splitlines()
    assert "exporting the network to ONNX once" in line and str(path) in line
    # a file of these weights in the cache is reused: nothing is exported, nothing said
    path.parent.mkdir(parents=True)
    shutil.copy(exported, path)
    assert onnx_backend.cached_export(model, tmp_path) == path
    assert capsys.readouterr().err == ""


def test_the_default_predictor_is_onnx_mirror_one_thread_detect_512(model, exported):
    """Issue 37: the default's settings, and ``backend="torch"`` the way back."""
    import inspect

    from dad3dheads.defaults import DEFAULT_SHIFT
    from dad3dheads.inference import Predictor
    from dad3dheads.inference.predictor import DEFAULT_SETTINGS

    assert DEFAULT_SETTINGS == {
        "flip": True,
        "shift": DEFAULT_SHIFT,
        "backend": None,  # ONNX on a CPU, torch on CUDA
        "device": "auto",
        "onnx_threads": 1,
        "detect_max_pixels": 512 * 512,
    }
    # DEFAULT_SETTINGS states Predictor's own defaults (shift: None means DEFAULT_SHIFT)
    params = inspect.signature(Predictor).parameters
    for key, value in DEFAULT_SETTINGS.items():
        want = None if key == "shift" else value
        assert params[key].default == want, key
    p = Predictor(model, onnx=exported)
    assert (p.backend, p.flip, p.shift) == ("onnx", True, DEFAULT_SHIFT)
    assert p.device == torch.device("cpu")
    assert p.detect_max_pixels == 512**2
    assert p._network is not None
    assert p._network.session.get_session_options().intra_op_num_threads == 1
    assert p.detector.threads == 1 and p.torch_threads is None
    assert Predictor(model, device="cpu", onnx=exported).backend == "onnx"
    torch_path = Predictor(model, backend="torch")
    assert torch_path.backend == "torch" and torch_path._network is None


def test_predict_cli_runs_the_onnx_backend_and_the_fast_path(exported, astronaut, tmp_path):
    from PIL import Image

    photo = tmp_path / "astronaut.png"
    Image.fromarray(astronaut).save(photo)
    heads = {}
    for name, flags in {
        "torch": ["--backend", "torch"],
        "onnx": ["--onnx", str(exported)],
        # the fast settings on the default model's export, then --fast itself (its own
        # 96 px model, exported into the cache)
        "fast settings": ["--fast", "--checkpoint", "default", "--onnx", str(exported)],
        "fast": ["--fast"],
    }.items():
        out = tmp_path / name.replace(" ", "_")
        with contextlib.redirect_stdout(io.StringIO()):
            rc = main(["predict", str(photo), "--out", str(out), "--no-progress", *flags])
        assert rc == 0
        heads[name] = json.loads((out / "astronaut.json").read_text())["heads"]
    assert all(len(h) == 1 for h in heads.values())
    a, b = (np.array(heads[k][0]["landmarks_68"]) for k in ("torch", "onnx"))
    assert np.abs(a - b).max() <= 2e-3  # the JSON's 3 decimals
    # one pass and a smaller detection, still the same face within pixels
    for name in ("fast settings", "fast"):
        assert np.abs(np.array(heads[name][0]["landmarks_68"]) - a).mean() < 5.0
    # --fast ran the fast model: its 96 px crop of the same detection, not the default's 128
    fast_crop, default_crop = heads["fast"][0]["crop"], heads["fast settings"][0]["crop"]
    assert fast_crop["scale"] == pytest.approx(default_crop["scale"] * 96 / 128, rel=1e-3)
    # and --fast with the default model's file is refused by name (another network)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["predict", str(photo), "--out", str(tmp_path / "x"), "--no-progress",
                   "--fast", "--onnx", str(exported)])  # fmt: skip
    assert rc == 1 and str(exported) in err.getvalue()


def test_export_and_backend_flags_are_checked_before_any_work(tmp_path, capsys):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["export", "onnx", "--out", str(tmp_path / "model.pt")])
    assert rc == 1 and "expected a .onnx file" in err.getvalue()
    with pytest.raises(SystemExit):
        main(["export", "onnx", "--out", str(tmp_path / "m.onnx"), "--batch", "0"])
    assert "a fixed batch is 1 to 256 crops" in capsys.readouterr().err
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["predict", str(tmp_path), "--out", str(tmp_path / "o"), "--for", "now",
                   "--fast"])  # fmt: skip
    assert rc == 1 and "predict --for now takes none of --fast" in err.getvalue()


def test_predict_dataset_on_the_onnx_backend_writes_the_torch_submission(exported, tmp_path):
    from dad3dheads.synth import SynthConfig, synthesize

    root = tmp_path / "d"
    synthesize(root, {"test": 4}, SynthConfig(seed=31, antialias=1), progress=False)
    subs = {}
    for name, flags in {"torch": [], "onnx": ["--onnx", str(exported)]}.items():
        out = tmp_path / f"{name}.json"
        with contextlib.redirect_stdout(io.StringIO()):
            rc = main(["predict-dataset", "--dataset", str(root), "--split", "test",
                       "--out", str(out), "--no-progress", *flags])  # fmt: skip
        assert rc == 0
        subs[name] = json.loads(out.read_text())
    assert subs["torch"].keys() == subs["onnx"].keys() and len(subs["torch"]) == 4
    for item, a in subs["torch"].items():
        b = subs["onnx"][item]
        for key in ("68_landmarks_2d", "N_landmarks_3d", "7_landmarks_3d"):
            assert np.abs(np.array(a[key]) - np.array(b[key])).max() <= 2e-3  # 3 decimals
        assert np.abs(np.array(a["rotation_matrix"]) - np.array(b["rotation_matrix"])).max() < 1e-5
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["predict-dataset", "--dataset", str(root), "--out", str(tmp_path / "x.json"),
                   "--backend", "torch", "--onnx", str(exported)])  # fmt: skip
    assert rc == 1 and "needs --backend onnx" in err.getvalue()


def test_a_damaged_cache_entry_is_exported_again(model, exported, tmp_path, monkeypatch, caplog):
    """Issue 36, M16: a cut-short cache file broke --fast and --backend onnx until deleted."""
    from dad3dheads.inference import onnx_backend

    monkeypatch.setenv("DAD3D_CACHE", str(tmp_path))
    path = onnx_backend.cache_path(model)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(exported.read_bytes()[:5000])
    made = []

    def export(m, out, *a, **k):
        made.append(out)
        shutil.copy(exported, out)

    monkeypatch.setattr(onnx_backend, "export_onnx", export)
    net = onnx_backend.OnnxNetwork.for_model(model)
    assert made == [path] and net.path == path
    assert "damaged" in caplog.text
    given = tmp_path / "mine.onnx"
    given.write_bytes(b"not onnx")
    with pytest.raises(InputError, match=r"mine\.onnx: not a readable ONNX model"):
        onnx_backend.OnnxNetwork.for_model(model, given)
    assert given.read_bytes() == b"not onnx"  # a file the user gave is never replaced


def test_outputs_of_the_wrong_shape_name_the_file(model, exported):
    """Issue 36, M15: --onnx with wrong output shapes gave an error without the file."""
    import torch

    from dad3dheads.inference.onnx_backend import OnnxNetwork

    net = OnnxNetwork(model, exported)
    x = torch.zeros(2, 3, model.image_size, model.image_size)
    outs = {k: torch.from_numpy(v) for k, v in net.run_array(x.numpy()).items()}
    net._as_pass(outs)  # its own outputs pass
    outs["vertices"] = outs["vertices"][:, :100]
    with pytest.raises(InputError, match=r"\.onnx: its output 'vertices' has shape \(2, 100, 3\)"):
        net._as_pass(outs)
