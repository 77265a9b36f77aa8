"""Checkpoints: the network's weights with what is needed to rebuild it, read safely.

A checkpoint is a ``torch.save`` dict with ``state_dict`` (the network's weights
under ``net.`` — or ``model.net.`` in a full ``dad3d train`` checkpoint, whose
Lightning module holds the :class:`~dad3dheads.model.regressor.HeadRegressor`
as ``model``) and ``dad3d``: the experiment config (its ``model`` section
rebuilds the network), the head model's name and content hash, the parameter
spec, the schema version and the dad3dheads version that wrote it, and, for a
run with ``optim.ema_decay``, the moving average of the weights
(:data:`EMA_KEY`). Files are read with ``weights_only=True``: tensors,
containers and primitives only, so that opening one cannot run code.
"""

from __future__ import annotations

import io
import re
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

import torch

from .. import __version__
from ..errors import InputError
from ..headmodel import HeadAssets, HeadModelData, assets_from_model, load_head_model
from ..io import atomic_write_bytes
from .config import ModelConfig, model_config_from_dict
from .regressor import HeadRegressor

__all__ = [
    "EMA_KEY",
    "SCHEMA_VERSION",
    "checkpoint_meta",
    "export_model",
    "head_model_and_assets",
    "is_machine_path",
    "load_model",
    "machine_paths",
    "network_state",
    "read_checkpoint",
    "without_machine_paths",
]

#: the ``dad3d`` entry holding the moving average of the network's floating-point weights
EMA_KEY = "ema_state_dict"
#: the layout of the ``dad3d`` entry this version writes (1: before it was recorded)
SCHEMA_VERSION = 2
#: the prefixes of the network's weights in a checkpoint's ``state_dict``
_NET_PREFIXES = ("model.net.", "net.")


def head_model_and_assets(cfg: ModelConfig) -> tuple[HeadModelData, HeadAssets]:
    """The head model a config names, and its topology assets (the authors' index files
    when ``cfg.assets`` names them, checked against the model; else the model's own)."""
    data = load_head_model(cfg.head_model)
    if cfg.assets:
        assets = HeadAssets.from_directory(cfg.assets)
        assets.check_model(data.num_vertices, data.name)
    else:
        assets = assets_from_model(data)
    return data, assets


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint's dict, read as tensors and plain data only (a pickle that names any
    other callable is refused, with the file in the message)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise InputError(
            f"{path}: not a readable dad3dheads checkpoint (loaded as tensors and plain "
            f"data only; anything else is refused so that no file runs code): {exc}"
        ) from exc
    if not isinstance(ckpt, dict) or "dad3d" not in ckpt or "state_dict" not in ckpt:
        raise InputError(f"{path}: not a dad3dheads checkpoint (no 'dad3d' entry)")
    return ckpt


def network_state(ckpt: dict[str, Any], ema: bool | None = None) -> dict[str, Any]:
    """The network's weights of a checkpoint (keys relative to the network): its EMA
    when it has one and ``ema`` is not ``False``, else the trained weights."""
    meta = ckpt["dad3d"]
    averaged = meta.get(EMA_KEY)
    if ema and averaged is None and meta.get("weights") != "ema":  # a slim export holds one set
        raise InputError("the checkpoint has no EMA weights (optim.ema_decay was 0)")
    state = {}
    for key, value in ckpt["state_dict"].items():
        for prefix in _NET_PREFIXES:
            if key.startswith(prefix):
                state[key[len(prefix) :]] = value
                break
    if averaged is not None and ema is not False:
        # the EMA holds the floating-point tensors; BatchNorm's step counters come from the rest
        state.update(averaged)
    return state


def checkpoint_meta(model: HeadRegressor, config: dict[str, Any]) -> dict[str, Any]:
    """The ``dad3d`` entry a checkpoint of ``model`` carries (``config``: the experiment's)."""
    return {
        "config": config,
        **model.describe(),
        "schema": SCHEMA_VERSION,
        "dad3dheads_version": __version__,
    }


def load_model(path: str | Path, ema: bool | None = None) -> HeadRegressor:
    """The network of a checkpoint, ready for inference (``eval`` mode).

    ``ema``: ``None`` loads the moving average of the weights when the run kept one,
    ``False`` the trained weights, ``True`` the average or an error. Accepts a full
    ``dad3d train`` checkpoint or a slim one from :func:`export_model`. The head model
    named in the checkpoint is loaded again and must have the same content hash as at
    training time; the parameter spec it saved must be the one this network decodes.
    The checkpoint's label is ``model.label``.
    """
    path = Path(path)
    ckpt = read_checkpoint(path)
    meta = ckpt["dad3d"]
    schema = int(meta.get("schema", 1))
    if schema > SCHEMA_VERSION:
        raise InputError(
            f"{path}: written by dad3dheads {meta.get('dad3dheads_version', '?')} (checkpoint "
            f"schema {schema}); this version {__version__} reads schema {SCHEMA_VERSION} or older"
        )
    config = meta.get("config")
    cfg = model_config_from_dict((config or {}).get("model", {}), f"{path}: config")
    data, assets = head_model_and_assets(cfg)
    model = HeadRegressor(cfg, data, assets)
    want = str(meta.get("head_model_sha256") or "")
    if want and model.head_model_hash and want != model.head_model_hash:
        raise InputError(
            f"{path}: trained with head model {meta.get('head_model')!r} of content hash "
            f"{want[:12]}..., but {cfg.head_model!r} now loads {model.head_model_hash[:12]}..."
        )
    saved_spec = meta.get("spec")
    if saved_spec is not None:
        ours = [list(f) for f in model.spec.fields]
        if [list(f) for f in saved_spec] != ours:
            raise InputError(
                f"{path}: its parameter layout {saved_spec} is not the one this network "
                f"decodes ({ours})"
            )
    try:
        model.net.load_state_dict(network_state(ckpt, ema))
    except RuntimeError as exc:
        raise InputError(f"{path}: the weights do not fit the config's network ({exc})") from exc
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from exc
    model.label = str(meta.get("label", ""))
    model.config = config
    return model.eval()


_WINDOWS_PATH = re.compile(r"^[A-Za-z]:[\\/]|^\\\\")


def is_machine_path(text: str) -> bool:
    """Whether ``text`` is an absolute path (POSIX, home-relative or Windows)."""
    return text.startswith(("/", "~")) or bool(_WINDOWS_PATH.match(text))


def machine_paths(value: Any, at: str = "") -> list[str]:
    """``key: text`` of every string in ``value`` (a checkpoint's ``dad3d`` entry) that
    holds an absolute path, alone, in a comma-joined list or after a ``name:`` prefix
    (``flame:PATH``), or names a temporary or home folder (``/tmp/``, ``/home/``,
    ``/root/``, ``/work/``, ``/Users/``)."""
    if isinstance(value, dict):
        return [m for k, v in value.items() for m in machine_paths(v, f"{at}.{k}".lstrip("."))]
    if isinstance(value, list | tuple):
        return [m for i, v in enumerate(value) for m in machine_paths(v, f"{at}[{i}]")]
    if not isinstance(value, str):
        return []
    folders = ("/tmp/", "/home/", "/root/", "/work/", "/Users/")
    parts = [p.strip() for p in value.split(",")]
    parts += [p.partition(":")[2] for p in parts if re.match(r"^\w{2,}:", p)]  # flame:PATH
    if any(is_machine_path(p) for p in parts) or any(f in value for f in folders):
        return [f"{at}: {value}"]
    return []


#: the config keys a checkpoint needs as they are to load: the head model's files
_LOAD_PATHS = (("model", "head_model"), ("model", "assets"))


def without_machine_paths(config: Any, _at: tuple[str, ...] = ()) -> Any:
    """``config`` (a checkpoint's experiment config) with each absolute path reduced to
    its file name (``/home/me/data/mix`` -> ``mix``; each of a comma-joined list), except
    the head model's files (``model.head_model``, ``model.assets``), which loading needs.
    So that a shared checkpoint does not carry the folders of the machine it came from."""
    if isinstance(config, dict):
        return {k: without_machine_paths(v, (*_at, str(k))) for k, v in config.items()}
    if isinstance(config, list | tuple):
        return type(config)(without_machine_paths(v, _at) for v in config)
    if not isinstance(config, str) or _at[-2:] in _LOAD_PATHS:
        return config
    parts = config.split(",")
    if not any(is_machine_path(p.strip()) for p in parts):
        return config
    names = []
    for part in parts:
        p = part.strip()
        if is_machine_path(p):
            p = (PureWindowsPath if _WINDOWS_PATH.match(p) else PurePosixPath)(p).name
        names.append(p)
    return ",".join(names)


def export_model(checkpoint: str | Path, out: str | Path, label: str) -> Path:
    """A slim copy of a checkpoint: network weights, config, head-model identity, ``label``.

    Drops the optimiser state and the head-model layer's buffers (rebuilt from the head
    model at load time). The weights are the run's moving average when it kept one
    (``dad3d.weights`` says which). The config's absolute paths become their file names
    (:func:`without_machine_paths`).
    """
    ckpt = read_checkpoint(checkpoint)
    meta = {k: v for k, v in ckpt["dad3d"].items() if k != EMA_KEY}
    if "config" in meta:
        meta["config"] = without_machine_paths(meta["config"])
    meta["weights"] = "ema" if EMA_KEY in ckpt["dad3d"] else meta.get("weights", "trained")
    meta.setdefault("schema", 1)
    meta = {**meta, "label": label, "epoch": ckpt.get("epoch")}
    return save_slim(out, meta, network_state(ckpt, None))


def save_slim(out: str | Path, meta: dict[str, Any], net_state: dict[str, Any]) -> Path:
    """Write a slim checkpoint (the ``dad3d`` entry ``meta`` and the network's weights
    ``net_state``, keys relative to the network) to ``out``, atomically."""
    buffer = io.BytesIO()
    torch.save({"dad3d": meta, "state_dict": {f"net.{k}": v for k, v in net_state.items()}}, buffer)
    out = Path(out)
    atomic_write_bytes(out, buffer.getvalue())
    return out
