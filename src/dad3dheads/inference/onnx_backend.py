"""The ONNX backend: the exported graph run by onnxruntime in place of the torch network.

:class:`OnnxNetwork` opens a file written by :func:`~dad3dheads.model.onnx_export.export_onnx`,
checks that its metadata is ours and belongs to the loaded checkpoint (same weights, head
model and parameter layout, same input size), and runs batches of crops through it. It
gives :func:`~dad3dheads.inference.tta.infer` what the torch network gives, one
:class:`~dad3dheads.model.regressor.Pass` per view: all the views of a batch of crops
(mirror, shifts, zooms) go through the graph as ONE batch, and undoing and averaging them
stays in the torch code both backends share. So every test-time augmentation works with
either backend, and the outputs agree within float32 rounding
(``tests/inference/test_onnx.py``).

The session is tuned for a small CPU: all graph optimisations (batch norm folded into
the convolutions, operator fusion), one intra-op thread per core unless told
(``Predictor`` asks for one), no inter-op parallelism, and no spin-waiting (the
detector and the network run one after the other, and threads left spinning by one
take the cores from the other).

Without a file, :func:`cached_export` exports the checkpoint once into a cache folder
(``DAD3D_CACHE``, else ``$XDG_CACHE_HOME/dad3dheads`` or ``~/.cache/dad3dheads``), named
by the weights' hash, and later runs reuse it; the first run says so in one line on
stderr. An entry that does not load (cut short, damaged) is exported again.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from .. import __version__
from ..defaults import MAX_FIXED_BATCH
from ..errors import InputError
from ..model.dad3dnet import DAD3DNetOutput
from ..model.onnx_export import (
    FORMAT,
    FORMAT_VERSION,
    INPUT_NAME,
    META_PREFIX,
    OPTIONAL_OUTPUTS,
    OUTPUT_NAMES,
    export_onnx,
    weights_sha256,
)
from ..model.regressor import HeadRegressor, Pass

__all__ = [
    "BACKENDS",
    "MAX_RUN_BATCH",
    "OnnxNetwork",
    "cache_dir",
    "cache_path",
    "cached_export",
    "read_metadata",
    "session_options",
]

log = logging.getLogger(__name__)

#: the network backends ``Predictor`` and ``dad3d predict`` take
BACKENDS = ("torch", "onnx")
#: the most crops one run of a dynamic-batch graph is given: past about 32 onnxruntime's
#: time per crop grows again on a small CPU (the activations outgrow the caches), so a
#: predict batch's views go through in such pieces
MAX_RUN_BATCH = 32


def cache_dir() -> Path:
    """Where exported graphs are cached: ``DAD3D_CACHE``, else the XDG cache folder."""
    env = os.environ.get("DAD3D_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "dad3dheads"


def cache_path(model: HeadRegressor, folder: str | Path | None = None) -> Path:
    """Where :func:`cached_export` keeps ``model``'s export: ``folder`` (default
    :func:`cache_dir`) ``/onnx/``, named by the weights' hash, the format and the
    dad3dheads version."""
    root = Path(folder) if folder is not None else cache_dir()
    return root / "onnx" / f"{weights_sha256(model)[:24]}-f{FORMAT_VERSION}-{__version__}.onnx"


def cached_export(model: HeadRegressor, folder: str | Path | None = None) -> Path:
    """A dynamic-batch ONNX file of ``model``, exported on first use to :func:`cache_path`
    and reused while the weights, the format and the dad3dheads version are the same.
    Needs the exporter's packages the first time."""
    path = cache_path(model, folder)
    if path.is_file():
        return path
    # one line on stderr, whatever the logging set-up: the first run waits for this
    print(
        f"dad3dheads: exporting the network to ONNX once (about half a minute; later runs "
        f"reuse it): {path} (the folder: DAD3D_CACHE; --backend torch skips it)",
        file=sys.stderr,
        flush=True,
    )
    try:
        export_onnx(model, path)
    except InputError as exc:
        raise InputError(
            f"the ONNX backend (the default) without --onnx FILE exports the checkpoint "
            f"first, and {exc}; or run the torch network (--backend torch, "
            "Predictor(backend='torch')), or export it elsewhere with dad3d export onnx "
            "and pass --onnx FILE"
        ) from None
    return path


def read_metadata(session: Any, path: Path) -> dict[str, str]:
    """The ``dad3d.`` metadata of an open session (prefix removed), or an ``InputError``
    naming ``path`` when the file is not one of ours or of a format this version cannot
    read."""
    raw = dict(session.get_modelmeta().custom_metadata_map)
    meta = {k[len(META_PREFIX) :]: v for k, v in raw.items() if k.startswith(META_PREFIX)}
    if meta.get("format") != FORMAT:
        raise InputError(
            f"{path}: not a dad3dheads ONNX export (its metadata has no {META_PREFIX}format = "
            f"{FORMAT!r}); write one with dad3d export onnx"
        )
    try:
        version = int(meta.get("format_version", ""))
    except ValueError:
        version = -1
    if version != FORMAT_VERSION:
        raise InputError(
            f"{path}: ONNX export format {meta.get('format_version')!r} (written by dad3dheads "
            f"{meta.get('dad3dheads_version', '?')}); this version {__version__} reads format "
            f"{FORMAT_VERSION}: export it again with dad3d export onnx"
        )
    return meta


def session_options(threads: int | None = None) -> Any:
    """onnxruntime session options for a few CPU cores (module docstring)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.intra_op_num_threads = int(threads or os.cpu_count() or 1)
    options.inter_op_num_threads = 1
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    options.add_session_config_entry("session.inter_op.allow_spinning", "0")
    return options


class OnnxNetwork:
    """An exported graph of ``model``'s network, run by onnxruntime on the CPU.

    Args:
        model: the checkpoint's network; the file must have been exported from the same
            weights (its ``weights_sha256``), head model and parameter layout.
        path: the ``.onnx`` file (:func:`~dad3dheads.model.onnx_export.export_onnx`).
        threads: onnxruntime's intra-op threads (default: one per core).
    """

    def __init__(self, model: HeadRegressor, path: str | Path, threads: int | None = None) -> None:
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: ONNX file not found")
        try:
            self.session = ort.InferenceSession(
                str(path), sess_options=session_options(threads), providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises its own exception types
            raise InputError(f"{path}: not a readable ONNX model ({exc})") from None
        self.path = path
        self.meta = read_metadata(self.session, path)
        self._check(model)
        self.model = model
        self.size = int(model.image_size)
        self.output_names = [o.name for o in self.session.get_outputs()]
        missing = [
            n
            for n in OUTPUT_NAMES
            if n not in self.output_names and (n not in OPTIONAL_OUTPUTS or model.view_frame)
        ]
        if missing:
            raise InputError(f"{path}: the graph lacks the outputs {missing}")
        batch = self.meta.get("batch", "dynamic")
        if batch != "dynamic" and not (batch.isdigit() and 0 < int(batch) <= MAX_FIXED_BATCH):
            raise InputError(
                f"{path}: metadata dad3d.batch = {batch!r}: expected dynamic or a size of 1 "
                f"to {MAX_FIXED_BATCH} crops"
            )
        self.batch = None if batch == "dynamic" else int(batch)

    @classmethod
    def for_model(
        cls, model: HeadRegressor, path: str | Path | None = None, threads: int | None = None
    ) -> OnnxNetwork:
        """The network of ``path``, or of the model's cached export (:func:`cached_export`).
        A cached file that does not load (cut short, damaged) is exported again, once, with
        a warning; a file the caller gave is never replaced."""
        if path is not None:
            return cls(model, path, threads)
        cached = cached_export(model)
        try:
            return cls(model, cached, threads)
        except InputError as exc:
            log.warning("the ONNX cache entry %s is damaged (%s): exporting it again", cached, exc)
            cached.unlink(missing_ok=True)
            return cls(model, cached_export(model), threads)

    def _check(self, model: HeadRegressor) -> None:
        """An ``InputError`` naming the file unless it is ``model``'s network."""
        m, where = self.meta, self.path
        if m.get("head_model") != model.head_model_name or (
            model.head_model_hash and m.get("head_model_sha256") != model.head_model_hash
        ):
            raise InputError(
                f"{where}: exported with head model {m.get('head_model')!r} "
                f"({str(m.get('head_model_sha256', ''))[:12]}...), but the checkpoint uses "
                f"{model.head_model_name!r} ({model.head_model_hash[:12]}...)"
            )
        layout = _json_entry(m, "parameter_layout", where)
        if layout != [list(f) for f in model.spec.fields]:
            raise InputError(f"{where}: its parameter layout {layout} is not the checkpoint's")
        spec = _json_entry(m, "input", where)
        size = spec.get("size") if isinstance(spec, dict) else None
        if size != int(model.image_size):
            raise InputError(
                f"{where}: takes {size} px crops, the checkpoint's network {model.image_size} px"
            )
        ours = weights_sha256(model)
        if m.get("weights_sha256") != ours:
            raise InputError(
                f"{where}: exported from other weights (sha256 "
                f"{str(m.get('weights_sha256', ''))[:12]}..., label {m.get('label', '')!r}) than "
                f"the checkpoint's ({ours[:12]}...): pass the checkpoint it was exported from "
                "(--checkpoint), or export this one (dad3d export onnx)"
            )

    def run_array(self, images: np.ndarray) -> dict[str, np.ndarray]:
        """The graph's outputs (by name) for ``(B, 3, S, S)`` float32 normalised crops, in
        pieces of at most :data:`MAX_RUN_BATCH` crops, or of the graph's fixed batch when
        it has one (the last piece then zero-padded)."""
        x = np.ascontiguousarray(images, dtype=np.float32)
        n, b = len(x), self.batch or MAX_RUN_BATCH
        if n <= b and self.batch is None:
            outs = self.session.run(self.output_names, {INPUT_NAME: x})
            return dict(zip(self.output_names, outs, strict=True))
        pieces: list[list[np.ndarray]] = []
        for start in range(0, n, b):
            chunk = x[start : start + b]
            if self.batch is not None and len(chunk) < b:
                chunk = np.concatenate([chunk, np.zeros((b - len(chunk), *x.shape[1:]), x.dtype)])
            outs = self.session.run(self.output_names, {INPUT_NAME: chunk})
            pieces.append([o[: min(b, n - start)] for o in outs])
        return {
            name: np.concatenate([p[i] for p in pieces]) for i, name in enumerate(self.output_names)
        }

    def __call__(self, inputs: Sequence[Tensor]) -> list[Pass]:
        """One :class:`Pass` per batch of crops in ``inputs`` (each ``(B, 3, S, S)``,
        normalised), all run through the graph together."""
        sizes = [int(x.shape[0]) for x in inputs]
        batch = torch.cat([x.float().contiguous() for x in inputs]).numpy()
        outs = {k: torch.from_numpy(v) for k, v in self.run_array(batch).items()}
        passes = []
        start = 0
        for n in sizes:
            part = {k: v[start : start + n] for k, v in outs.items()}
            start += n
            passes.append(self._as_pass(part))
        return passes

    def _check_shapes(self, o: dict[str, Tensor]) -> None:
        """An ``InputError`` naming the file when an output's shape is not the one this
        checkpoint's network gives (a graph edited or exported from something else)."""
        batch = int(o["params"].shape[0]) if "params" in o else 0
        for key, want in _expected_shapes(self.model, batch).items():
            got = tuple(o[key].shape) if key in o else None
            if got != want:
                raise InputError(
                    f"{self.path}: its output {key!r} has shape {got}, the checkpoint's "
                    f"network gives {want}: export this checkpoint with dad3d export onnx"
                )

    def _as_pass(self, o: dict[str, Tensor]) -> Pass:
        """A :class:`Pass` of the graph's outputs for one batch of crops. ``out`` holds
        the parameters and the landmark head's points (the heatmaps, which inference
        never reads, are not outputs of the graph: an empty tensor)."""
        self._check_shapes(o)
        log_focal = o.get("log_focal") if self.model.view_frame else None
        head = o["landmarks_head"]
        out = DAD3DNetOutput(
            params=o["params"],
            landmarks=head / self.size,
            heatmaps=torch.empty(0),
            log_focal=log_focal,
        )
        return Pass(
            out=out,
            params=self.model.spec.unpack(o["params"]),
            vertices=o["vertices"],
            rotation=o["rotation"],
            translation=o["translation"],
            factor=o["factor"],
            landmarks=head,
            log_focal=log_focal,
            anchor=o["anchor"],
        )


def _expected_shapes(model: HeadRegressor, batch: int) -> dict[str, tuple[int, ...]]:
    """The shapes the graph's main outputs must have for ``batch`` crops of ``model``."""
    V = int(model.layer.v_template.shape[-1])
    return {
        "params": (batch, int(model.spec.size)),
        "landmarks_head": (batch, 68, 2),
        "vertices": (batch, V, 3),
        "rotation": (batch, 3, 3),
    }


def _json_entry(meta: dict[str, str], key: str, path: Path) -> Any:
    """The JSON value of the metadata entry ``dad3d.<key>``, or an ``InputError`` naming
    ``path`` when it is missing or not JSON."""
    try:
        return json.loads(meta[key])
    except (KeyError, ValueError):
        raise InputError(f"{path}: metadata {META_PREFIX}{key} is missing or not JSON") from None
