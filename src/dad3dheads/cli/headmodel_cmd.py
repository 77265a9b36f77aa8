"""``dad3d headmodel export``: evaluate a head model and write a mesh."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import torch

from ..headmodel import HeadModelLayer, load_head_model, save_mesh

PARAM_KEYS = {
    "shape": None,
    "expression": None,
    "global_pose": 3,
    "neck_pose": 3,
    "jaw_pose": 3,
    "eye_pose": 6,
}


def register(sub: Any) -> None:
    p = sub.add_parser("headmodel", help="head models: export meshes")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True
    e = verbs.add_parser(
        "export",
        help="evaluate the model at given parameters and write an OBJ / PLY mesh",
        description="Evaluate a head model (plain model space, metres; no DAD-3DNet offset) "
        "and write the mesh. params.json may hold shape, expression (any length up to the "
        "model's), global_pose, neck_pose, jaw_pose (axis-angle, 3 each, radians) and eye_pose "
        "(6: left then right), in FLAME joint order; missing keys are zero.",
    )
    e.add_argument("--model", required=True, help="flame:PATH, npz:PATH, or flame ($DAD3D_FLAME)")
    e.add_argument("--out", required=True, type=Path, help="mesh file (.obj or .ply)")
    e.add_argument("--params", type=Path, help="JSON file of parameters")
    e.set_defaults(func=run_export)


def read_params(path: Path, num_shape: int, num_expression: int) -> dict[str, torch.Tensor]:
    """Read and validate a params.json; errors name the file and the key."""
    try:
        raw = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror})") from exc
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a JSON object with keys {sorted(PARAM_KEYS)}")
    unknown = sorted(set(raw) - set(PARAM_KEYS))
    if unknown:
        raise ValueError(f"{path}: unknown keys {unknown}; allowed: {sorted(PARAM_KEYS)}")
    limits = {"shape": num_shape, "expression": num_expression}
    out = {}
    for key, value in raw.items():
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        ):
            raise ValueError(f"{path}: '{key}' must be a list of finite numbers")
        want = PARAM_KEYS[key]
        if want is not None and len(value) != want:
            raise ValueError(f"{path}: '{key}' must have {want} values, got {len(value)}")
        if want is None and len(value) > limits[key]:
            raise ValueError(
                f"{path}: '{key}' has {len(value)} values, the model has {limits[key]}"
            )
        out[key] = torch.tensor([value], dtype=torch.float64)
    return out


def run_export(args: argparse.Namespace) -> int:
    data = load_head_model(args.model)
    layer = HeadModelLayer(data, dtype=torch.float64)
    params = read_params(args.params, layer.num_shape, layer.num_expression) if args.params else {}
    with torch.no_grad():
        out = layer(**params, batch_size=1)
    save_mesh(args.out, out.vertices[0].numpy(), data.faces)
    print(f"wrote {args.out} ({data.num_vertices} vertices, {len(data.faces)} faces, {data.name})")
    return 0
