"""``dad3d headmodel export``: evaluate a head model and write a mesh."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io import read_text
from ._args import int_at_least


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
    e.add_argument(
        "--model", required=True, help="open, flame:PATH, npz:PATH, or flame ($DAD3D_FLAME)"
    )
    e.add_argument("--out", required=True, type=Path, help="mesh file (.obj or .ply)")
    e.add_argument("--params", type=Path, help="JSON file of parameters")
    e.set_defaults(func=run_export)
    sh = verbs.add_parser(
        "sheet",
        help="render a contact sheet: identities by age group, expressions, jaw, gaze",
        description="A grid of shaded renders: random identities of each age group "
        "(alternating gender), then expressions, jaw opening and gaze on the mean adult.",
    )
    sh.add_argument("--model", default="open", help="open (default) or npz:PATH")
    sh.add_argument("--out", required=True, type=Path, help="PNG file")
    sh.add_argument("--seed", type=int, default=0, help="random identities' seed (default 0)")
    sh.add_argument(
        "--per-row", type=int_at_least(1), default=6, help="identities per age group (default 6)"
    )
    sh.set_defaults(func=run_sheet)


def read_params(path: Path, num_shape: int, num_expression: int) -> dict[str, Any]:
    """Read and validate a params.json (tensors by key); errors name the file and the key."""
    import torch

    from ..headmodel.layer import LAYER_INPUTS as PARAM_KEYS

    try:
        raw = json.loads(read_text(path, "a params.json"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(raw, dict):
        raise InputError(f"{path}: expected a JSON object with keys {sorted(PARAM_KEYS)}")
    unknown = sorted(set(raw) - set(PARAM_KEYS))
    if unknown:
        raise InputError(f"{path}: unknown keys {unknown}; allowed: {sorted(PARAM_KEYS)}")
    limits = {"shape": num_shape, "expression": num_expression}
    out = {}
    for key, value in raw.items():
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        ):
            raise InputError(f"{path}: '{key}' must be a list of finite numbers")
        want = PARAM_KEYS[key]
        if want is not None and len(value) != want:
            raise InputError(f"{path}: '{key}' must have {want} values, got {len(value)}")
        if want is None and len(value) > limits[key]:
            raise InputError(
                f"{path}: '{key}' has {len(value)} values, the model has {limits[key]}"
            )
        out[key] = torch.tensor([value], dtype=torch.float64)
    return out


def run_export(args: argparse.Namespace) -> int:
    import torch

    from ..headmodel import HeadModelLayer, load_head_model, save_mesh

    data = load_head_model(args.model)
    layer = HeadModelLayer(data, dtype=torch.float64)
    params = read_params(args.params, layer.num_shape, layer.num_expression) if args.params else {}
    with torch.no_grad():
        out = layer(**params, batch_size=1)
    save_mesh(args.out, out.vertices[0].numpy(), data.faces)
    print(f"wrote {args.out} ({data.num_vertices} vertices, {len(data.faces)} faces, {data.name})")
    return 0


def run_sheet(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from ..headmodel import HeadModelLayer, load_head_model
    from ..openhead import AGE_GROUPS, GENDERS, sample_identity
    from ..openhead.appearance import SKIN_TONES, vertex_colors
    from ..openhead.sheet import render_sheet

    data = load_head_model(args.model)
    if "identity_group_means" not in data.extras:
        raise InputError(f"{data.name}: a sheet needs the open model's identity cells")
    layer = HeadModelLayer(data, dtype=torch.float64)
    rng = np.random.default_rng(args.seed)
    names = list(data.metadata.get("expression_names", []))
    rows, colors = [], []
    n = args.per_row

    def mesh(**params: Any) -> np.ndarray:
        with torch.no_grad():
            return layer(**params, batch_size=1).vertices[0].numpy()

    for age in AGE_GROUPS:
        cells = []
        for k in range(n):
            gender = GENDERS[k % 2]
            beta = sample_identity(data, age, gender, 1, rng)
            cells.append((f"{gender}", mesh(shape=torch.as_tensor(beta))))
            colors.append(vertex_colors(data, tone=int(rng.integers(len(SKIN_TONES))), seed=k))
        rows.append((age.replace("_", " "), cells))
    adult = np.mean(np.asarray(data.extras["identity_group_means"])[2:], axis=0)[None]
    shape = torch.as_tensor(adult)
    mid_tone = vertex_colors(data, tone=2)

    def expr(**weights: float) -> Any:
        e = torch.zeros(1, layer.num_expression, dtype=torch.float64)
        for key, w in weights.items():
            e[0, names.index(key)] = w
        return e

    jaw_angle = float(data.metadata.get("jaw_open_angle_rad", 0.35))
    expressions = [
        ("neutral", {}),
        ("smile", {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}),
        ("brows up", {"browInnerUp": 1.0, "browOuterUpLeft": 1.0, "browOuterUpRight": 1.0}),
        ("blink", {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0}),
        ("pucker", {"mouthPucker": 1.0}),
        ("sneer", {"noseSneerLeft": 1.0, "noseSneerRight": 1.0, "mouthUpperUpLeft": 0.6}),
    ][:n]
    rows.append(
        ("expression", [(t, mesh(shape=shape, expression=expr(**w))) for t, w in expressions])
    )
    colors += [mid_tone] * len(expressions)
    jaw = [
        ("jaw 0", 0.0, {}),
        ("jaw open", jaw_angle, {"jawOpen": 1.0}),
        ("jaw 0.5", 0.5 * jaw_angle, {"jawOpen": 0.5}),
        ("gaze left", 0.0, {}),
        ("gaze right", 0.0, {}),
        ("gaze up", 0.0, {}),
    ][:n]
    gaze = {"gaze left": (0.0, 0.35), "gaze right": (0.0, -0.35), "gaze up": (-0.3, 0.0)}
    cells = []
    for title, angle, w in jaw:
        eye = torch.zeros(1, 6, dtype=torch.float64)
        if title in gaze:
            pitch, yaw = gaze[title]
            eye[0, [0, 3]] = pitch
            eye[0, [1, 4]] = yaw
        jp = torch.tensor([[angle, 0.0, 0.0]], dtype=torch.float64)
        cells.append((title, mesh(shape=shape, expression=expr(**w), jaw_pose=jp, eye_pose=eye)))
    rows.append(("jaw / gaze", cells))
    colors += [mid_tone] * len(cells)
    render_sheet(rows, data.faces, args.out, colors=colors)
    print(f"wrote {args.out}")
    return 0
