"""The network and its head-model decoder as ONE ONNX graph, with its contract in the metadata.

:func:`export_onnx` writes what :meth:`~dad3dheads.model.regressor.HeadRegressor.run`
computes (DAD-3DNet, the parameter vector unpacked, the head-model layer, the 6D
rotation made a matrix) plus the one-pass result posed into the crop, so that the
file serves two readers:

* ``dad3dheads`` itself (:mod:`dad3dheads.inference.onnx_backend`): the test-time
  views of a crop go through the graph as one batch, and undoing and averaging them
  stays outside, in the same code as the torch path (:mod:`dad3dheads.inference.tta`);
* anyone with onnxruntime and no ``dad3dheads``: one crop in, its mesh in crop pixels,
  68 landmarks, rotation and parameters out; the metadata (:func:`contract`) says how
  to make the crop and how to read the outputs (``docs/inference.md``).

Inputs and outputs (``B`` the batch, ``S`` the input size, ``V`` the head model's
vertices, all float32):

=================  ==============  =====================================================
name               shape           what
=================  ==============  =====================================================
``images``         ``(B, 3, S, S)``  RGB crops, ImageNet-normalised (metadata ``input``)
``params``         ``(B, P)``      the parameter vector (layout in ``parameter_layout``)
``vertices``       ``(B, V, 3)``   model space, metres: shape, expression and jaw only
``crop_vertices``  ``(B, V, 3)``   the posed mesh in crop pixels (x, y, depth)
``landmarks_68``   ``(B, 68, 2)``  crop pixels: the mean of the mesh's and the head's
``landmarks_head`` ``(B, 68, 2)``  crop pixels: the landmark head's points
``rotation``       ``(B, 3, 3)``   the head's rotation in the network's frame
``translation``    ``(B, 2)``      weak-perspective translation, crop units [-1, 1]
``factor``         ``(B, 1)``      the weak-perspective factor ``1 + s``
``anchor``         ``(B, 2)``      where the viewing ray meets the crop (translation units)
``log_focal``      ``(B, 1)``      log focal length, crop units (view-frame models only)
=================  ==============  =====================================================

The exporter is torch's (``torch.onnx.export(dynamo=True)``), which needs the
packages ``onnx`` and ``onnxscript`` (dependencies of the base install, as
onnxruntime is). The opset written is :func:`export_opset`'s: one that the
installed onnxruntime runs.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from .. import __version__
from ..data.boxes import HEAD_BOX_SCALE, HEAD_BOX_SHIFT
from ..errors import InputError
from ..geometry.rotations import rotation_6d_to_matrix
from ..io import atomic_path
from ..preprocess import EVAL_EXTENSION, IMAGENET_MEAN, IMAGENET_STD
from .dad3dnet import pose_to_crop
from .regressor import HeadRegressor

__all__ = [
    "EXPORT_INSTALL_HINT",
    "FORMAT",
    "FORMAT_VERSION",
    "INPUT_NAME",
    "META_PREFIX",
    "OPTIONAL_OUTPUTS",
    "OUTPUT_NAMES",
    "OnnxGraph",
    "contract",
    "export_onnx",
    "weights_sha256",
]

log = logging.getLogger(__name__)

#: the metadata's ``dad3d.format``: what marks a file as ours
FORMAT = "dad3dheads-onnx"
#: the layout of inputs, outputs and metadata this version writes and reads
FORMAT_VERSION = 1
#: every metadata key this module writes starts with it
META_PREFIX = "dad3d."
INPUT_NAME = "images"
#: the graph's outputs, in order (``log_focal`` only for a view-frame model)
OUTPUT_NAMES = (
    "params",
    "vertices",
    "crop_vertices",
    "landmarks_68",
    "landmarks_head",
    "rotation",
    "translation",
    "factor",
    "anchor",
    "log_focal",
)
OPTIONAL_OUTPUTS = ("log_focal",)
#: what to tell a user whose environment cannot export
EXPORT_INSTALL_HINT = (
    "exporting to ONNX needs the packages onnx and onnxscript, dependencies of dad3dheads "
    "that are missing here: pip install onnx onnxscript"
)
#: the largest batch a dynamic-batch graph is traced for (a bound the exporter wants)
MAX_DYNAMIC_BATCH = 65536
#: the ONNX opset written when the installed onnxruntime runs it (:func:`export_opset`)
OPSET = 18
#: the oldest opset torch's exporter (``dynamo=True``) writes
MIN_OPSET = 18


def weights_sha256(model: HeadRegressor) -> str:
    """The SHA-256 of the network's weights and buffers (names and bytes, sorted by name):
    what ties an exported file to the checkpoint it came from, whatever file the weights
    were read from (a full training checkpoint or its slim export)."""
    h = hashlib.sha256()
    for name, value in sorted(model.net.state_dict().items()):
        h.update(name.encode())
        t = value.detach().cpu().contiguous()
        h.update(str(t.dtype).encode())
        h.update(t.numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


class OnnxGraph(nn.Module):
    """What the ONNX file computes (module docstring), as a torch module to export.

    Its outputs are :meth:`HeadRegressor.run`'s (a test compares them) plus the
    one-pass pose into the crop, ``crop_vertices`` and ``landmarks_68``, as
    :func:`~dad3dheads.inference.tta.infer` makes them for a single view. The pose is
    computed on coordinate planes ``(B, 3, V)``: onnxruntime broadcasts a ``(B, 1, 3)``
    operand over ``(B, V, 3)`` element by element, which cost 1 ms per face.
    """

    def __init__(self, model: HeadRegressor) -> None:
        super().__init__()
        if model.layer.num_joints != 5:
            raise InputError(
                f"{model.head_model_name}: ONNX export needs a five-joint (FLAME-layout) head "
                f"model, this one has {model.layer.num_joints} joints"
            )
        self.model = model

    def forward(self, images: Tensor) -> tuple[Tensor, ...]:
        """``images (B, 3, S, S)`` -> the outputs of :data:`OUTPUT_NAMES` (``log_focal``
        only when the network has a focal head)."""
        m = self.model
        S = m.image_size
        out = m.net(images)
        p = m.spec.unpack(out.params)
        zero = torch.zeros_like(p.jaw)
        # the layer's pose order: global, neck, jaw, left eye, right eye
        pose = torch.stack([zero, zero, p.jaw, zero, zero], dim=1)
        planes = m.layer.skin_planes(torch.cat([p.shape, p.expression], dim=1), pose)
        R = rotation_6d_to_matrix(p.rotation)
        t = p.translation[:, :2]
        factor = 1.0 + p.scale
        # ((R (v + offset)) * (1 + s) + [t, 0] + 1) / 2 * S, on planes
        crop = pose_to_crop(planes, R, p.scale, t, S, planar=True)
        # the mesh's 68: barycentric blends of three vertices each, on the x and y planes
        mesh = (crop[:, :2, m.lmk_idx] * m.lmk_w).sum(-1).transpose(1, 2)
        head = out.landmarks * S
        outputs = [
            out.params,
            planes.transpose(1, 2),
            crop.transpose(1, 2),
            (mesh + head) / 2,
            head,
            R,
            t,
            factor,
            t,  # the anchor: the viewing ray meets the crop at the translation
        ]
        if out.log_focal is not None:
            outputs.append(out.log_focal)
        return tuple(outputs)


@dataclass(frozen=True)
class ExportInfo:
    """What :func:`export_onnx` wrote: the file, its metadata, the batch it takes."""

    path: Path
    metadata: dict[str, str]
    batch: int | None


def contract(model: HeadRegressor, batch: int | None, label: str = "") -> dict[str, str]:
    """The metadata an exported file carries: the preprocessing contract and the
    identity of the network and head model (every value a string; JSON where it is
    structured). Keys: ``dad3d.`` plus

    * ``format``, ``format_version``, ``dad3dheads_version``: what wrote the file;
    * ``input``: the input's name, layout, size, channel order, value range and
      normalisation (``(x / 255 - mean) / std`` per channel);
    * ``crop``: how a crop is made from a photo (face box -> head box, the 10 %
      extension, clamping, resize of the longest side, centre padding, the sampling);
    * ``outputs``: each output's shape and meaning;
    * ``head_model``, ``head_model_sha256``, ``num_vertices``, ``parameter_layout``,
      ``rotation_frame``, ``weights_sha256``, ``label``, ``batch``.
    """
    S = int(model.image_size)
    hx, hy = HEAD_BOX_SCALE
    sx, sy = HEAD_BOX_SHIFT
    view = model.view_frame
    outputs = {
        "params": "(B, P) the parameter vector, packed as parameter_layout",
        "vertices": "(B, V, 3) head-model space, metres: shape, expression and jaw, no pose",
        "crop_vertices": "(B, V, 3) the posed mesh in crop pixels: x, y and depth (pixel units, "
        "larger is farther)",
        "landmarks_68": "(B, 68, 2) crop pixels: mean of the mesh's 68 and the landmark head's",
        "landmarks_head": "(B, 68, 2) crop pixels: the landmark head's points",
        "rotation": "(B, 3, 3) head rotation, vision frame (x right, y down, z away), in the "
        + ("frame of the viewing ray through the anchor" if view else "camera frame"),
        "translation": "(B, 2) weak-perspective translation, crop units: pixel = (t + 1) / 2 * S",
        "factor": "(B, 1) weak-perspective factor 1 + s: crop = ((R (v + [0, 0, 0.05]) * factor "
        "+ [t, 0]) + 1) / 2 * S",
        "anchor": "(B, 2) where the viewing ray meets the crop, translation units",
    }
    if view:
        outputs["log_focal"] = (
            "(B, 1) log of the focal length in crop units: f_image_px = exp(log_focal) * S / "
            "crop_scale"
        )
    meta = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "dad3dheads_version": __version__,
        "input": json.dumps(
            {
                "name": INPUT_NAME,
                "layout": "NCHW",
                "size": S,
                "channels": "RGB",
                "dtype": "float32",
                "scale": "x = pixel / 255 (0..1), then (x - mean) / std per channel",
                "mean": list(IMAGENET_MEAN),
                "std": list(IMAGENET_STD),
            }
        ),
        "crop": json.dumps(
            {
                "head_box_from_face_box": {
                    "scale": [hx, hy],
                    "centre_shift": [sx, sy],
                    "rule": "same centre moved by centre_shift * (w, h), sides scaled by scale",
                },
                "extension_per_side": EVAL_EXTENSION,
                "box": "x0 = floor(x - e w), y0 = floor(y - e h), x1 = ceil(x + w + e w), "
                "y1 = ceil(y + h + e h), clamped to the image",
                "resize": f"longest side to {S}: scale = {S} / max(x1 - x0, y1 - y0)",
                "pad": "centred: pad = (S - round(side * scale)) // 2 per axis, black (0 before "
                "normalisation)",
                "transform": "crop = (image - (x0, y0)) * scale + pad (corner-origin pixels)",
                "sampling": "bilinear at output pixel centres mapped back to the image (pixel "
                "centres at k + 0.5), outside the image 0; an image reduced more than 2x is "
                "box-filtered by floor(1 / scale) first",
            }
        ),
        "outputs": json.dumps(outputs),
        "head_model": model.head_model_name,
        "head_model_sha256": model.head_model_hash,
        "num_vertices": str(model.layer.num_vertices),
        "parameter_layout": json.dumps([list(f) for f in model.spec.fields]),
        "rotation_frame": "view" if view else "camera",
        "weights_sha256": weights_sha256(model),
        "label": label or model.label,
        "batch": "dynamic" if batch is None else str(batch),
    }
    return {META_PREFIX + k: v for k, v in meta.items()}


def _require_exporter() -> None:
    """An ``InputError`` with the install line when ``onnx`` / ``onnxscript`` are missing."""
    try:
        import onnx  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError as exc:
        raise InputError(f"{EXPORT_INSTALL_HINT} ({exc})") from None


def runtime_runs_opset(opset: int) -> bool:
    """Whether the installed onnxruntime opens a model of the default domain's ``opset``
    (a one-node probe graph, stamped with the oldest IR version that opset needs)."""
    import onnxruntime as ort
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "probe", [x], [y])
    ops = [helper.make_opsetid("", opset)]
    probe = helper.make_model(
        graph, opset_imports=ops, ir_version=helper.find_min_ir_version_for(ops)
    )
    try:
        ort.InferenceSession(probe.SerializeToString(), providers=["CPUExecutionProvider"])
    except Exception:  # onnxruntime raises its own classes for a model it refuses
        return False
    return True


@functools.cache
def runtime_max_opset() -> int:
    """The newest default-domain opset the installed onnxruntime runs, from
    ``onnx``'s newest down to :data:`MIN_OPSET`; ``MIN_OPSET - 1`` when it runs none
    of them. onnx's helpers stamp their own newest opset, which may be newer than
    any released onnxruntime runs ("opset 29 is under development")."""
    from onnx import defs

    for opset in range(defs.onnx_opset_version(), MIN_OPSET - 1, -1):
        if runtime_runs_opset(opset):
            return opset
    return MIN_OPSET - 1


def export_opset() -> int:
    """The opset :func:`export_onnx` writes: :data:`OPSET`, or the newest the installed
    onnxruntime runs when that is older; an ``InputError`` when the runtime runs no opset
    torch's exporter writes."""
    _require_exporter()
    newest = runtime_max_opset()
    if newest < MIN_OPSET:
        import onnxruntime as ort

        raise InputError(
            f"the installed onnxruntime {ort.__version__} runs no ONNX opset from "
            f"{MIN_OPSET} on, the oldest that torch's exporter writes: "
            "pip install --upgrade onnxruntime"
        )
    return min(OPSET, newest)


def export_onnx(
    model: HeadRegressor, out: str | Path, batch: int | None = None, label: str = ""
) -> ExportInfo:
    """Write ``model`` (eval mode) as one ONNX graph to ``out``, atomically.

    ``batch``: ``None`` for a dynamic batch dimension (any number of crops per run, what
    the test-time views need), or a fixed batch size. The metadata is :func:`contract`'s.
    torch's exporter chatters on stdout; that is kept out of the caller's output.
    """
    from ..defaults import MAX_FIXED_BATCH

    if batch is not None and not 1 <= batch <= MAX_FIXED_BATCH:
        raise InputError(f"batch must be 1 to {MAX_FIXED_BATCH} crops or dynamic, got {batch}")
    opset = export_opset()
    out = Path(out)
    if out.suffix.lower() != ".onnx":
        raise InputError(f"{out}: the output of an ONNX export must end in .onnx")
    graph = OnnxGraph(model.eval()).eval()
    S = int(model.image_size)
    example = torch.zeros(batch or 2, 3, S, S)
    names = list(OUTPUT_NAMES if model.view_frame else OUTPUT_NAMES[:-1])
    dynamic: dict[str, Any] | None = None
    if batch is None:
        dim = torch.export.Dim("batch", min=1, max=MAX_DYNAMIC_BATCH)
        dynamic = {"images": {0: dim}}
    chatter = io.StringIO()
    with torch.no_grad(), contextlib.redirect_stdout(chatter):
        program = torch.onnx.export(
            graph,
            (example,),
            None,
            input_names=[INPUT_NAME],
            output_names=names,
            dynamic_shapes=dynamic,
            dynamo=True,
            external_data=False,
            opset_version=opset,
            verbose=False,
        )
    if program is None:  # pragma: no cover - dynamo=True always returns the program
        raise RuntimeError("torch.onnx.export returned no program")
    log.debug("torch.onnx.export: %s", chatter.getvalue().strip())
    _check_batch_kept(program, batch)
    meta = contract(model, batch, label)
    program.model.metadata_props.update(meta)
    program.model.producer_name = "dad3dheads"
    program.model.producer_version = __version__
    try:
        with atomic_path(out) as tmp:
            program.save(tmp, external_data=False)
    except OSError as exc:  # the temporary file's name is ours: name the user's
        raise InputError(f"{out}: cannot write the ONNX file ({exc.strerror or exc})") from None
    return ExportInfo(out, meta, batch)


def _check_batch_kept(program: Any, batch: int | None) -> None:
    """torch's exporter falls back to a fixed batch when the graph pins it; a graph
    asked to take any batch must really have a symbolic first dimension."""
    shape = program.model.graph.inputs[0].shape
    first = None if shape is None else shape[0]
    if batch is None and isinstance(first, int):
        raise RuntimeError(
            f"the exported graph fixed its batch at {first}: some step pins the batch size "
            "(a Python loop or int() of a shape); the dynamic export is broken"
        )
