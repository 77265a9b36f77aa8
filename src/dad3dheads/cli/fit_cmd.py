"""``dad3d fit``: fit the head model to an image's pins or 2D landmarks (no network).

Writes what ``dad3d predict`` writes (``<stem>.json``, ``<stem>_0.obj``,
``<stem>_overlay.png``) plus the fit's parameters, the dataset's model-view and
projection matrices and the residual of every pin (``docs/annotate.md``).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from ..errors import InputError, UsageError
from ..io import shown_path
from ._args import check_output_folder, float_in, int_at_least

_focal = float_in(10.0, 1e6, "a number of pixels")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "fit",
        help="fit the head model to pins or 68 landmarks of one image (no network)",
        description=(
            "Fit the head model (shape, expression, jaw, pose; the focal length with "
            "--fit-focal) to pins (mesh points placed on pixels) and/or 68 2D landmarks, "
            "and write the JSON, OBJ and overlay of dad3d predict plus the fitted "
            "parameters, the dataset's matrices and the residual of every pin."
        ),
    )
    p.add_argument("image", type=Path, help="the photo")
    p.add_argument(
        "--pins",
        type=Path,
        help='JSON: [{"vertex": i, "x": px, "y": px} or {"face": f, "bary": [a, b, c], '
        '"x": px, "y": px}, ...] (or {"pins": [...]})',
    )
    p.add_argument(
        "--landmarks",
        type=Path,
        help="68 landmarks: an iBUG .pts file, a JSON list of 68 [x, y] (null for a "
        'missing point), {"landmarks_68": [...], "visibility": [...]}, or a dad3d predict '
        "JSON (its first head, or --head)",
    )
    p.add_argument("--head", type=int_at_least(0), default=0, help="the head of a predict JSON")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--head-model", default="open", help="open, flame:PATH or npz:PATH")
    p.add_argument("--assets", help="the authors' index files, for a FLAME head model")
    p.add_argument("--focal", type=_focal, metavar="PX", help="focal length in pixels")
    p.add_argument("--fit-focal", action="store_true", help="also fit the focal length")
    p.add_argument("--num-shape", type=int_at_least(0), help="shape coefficients fitted")
    p.add_argument("--num-expression", type=int_at_least(0), help="expression coefficients fitted")
    p.set_defaults(func=run_fit)


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None


def _finite(v: Any) -> bool:
    """A JSON number that is finite as a float (an integer of 400 digits is not)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def read_landmarks(path: Path, head: int = 0) -> tuple[Any, Any]:
    """``(68, 2)`` landmarks and ``(68,)`` visibility from the formats of ``--landmarks``."""
    import numpy as np

    if path.suffix.lower() == ".pts":
        from ..data.landmarks2d import read_pts

        return read_pts(path), np.ones(68)
    raw = _read_json(path)
    vis = None
    if isinstance(raw, dict) and "heads" in raw:
        heads = raw["heads"]
        if not isinstance(heads, list) or not 0 <= head < len(heads):
            raise InputError(f"{path}: no head {head} (the file has {len(heads)})")
        raw = heads[head]
    if isinstance(raw, dict):
        vis = raw.get("visibility")
        # a predict head: its jaw on the model's own points, which the fitter's are
        raw = raw.get("landmarks_68_3d") or raw.get("landmarks_68")
    if not isinstance(raw, list) or len(raw) != 68:
        got = f"{len(raw)} entries" if isinstance(raw, list) else type(raw).__name__
        raise InputError(f"{path}: expected 68 landmarks, got {got}")
    pts = np.zeros((68, 2))
    seen = np.ones(68)
    for i, p in enumerate(raw):
        if p is None:
            seen[i] = 0.0
            continue
        ok = isinstance(p, list) and len(p) >= 2
        if not ok or not all(_finite(v) for v in p[:2]):
            raise InputError(f"{path}: landmark {i} must be [x, y] or null, got {p!r}")
        pts[i] = p[:2]
    if vis is not None:
        from ..fitting.pins import MAX_PIN_WEIGHT

        if not isinstance(vis, list) or not all(_finite(x) for x in vis):
            raise InputError(f"{path}: visibility must be 68 finite numbers >= 0")
        v = np.asarray(vis, np.float64)
        if v.shape != (68,) or (v < 0).any() or (v > MAX_PIN_WEIGHT).any():
            raise InputError(f"{path}: visibility must be 68 numbers from 0 to {MAX_PIN_WEIGHT:g}")
        seen = seen * v
    return pts, seen


def run_fit(args: argparse.Namespace) -> int:
    import numpy as np
    import orjson
    from PIL import Image

    from ..data.images import load_rgb
    from ..fitting import HeadFitter, pins_from_json
    from ..fitting.report import fit_head_json, fitted_head
    from ..headmodel import HeadAssets, assets_from_model, load_head_model
    from ..headmodel.export import save_obj
    from ..inference.outputs import draw_head
    from ..io import atomic_path, atomic_write_bytes

    if args.pins is None and args.landmarks is None:
        raise UsageError("give --pins, --landmarks or both")
    image = load_rgb(args.image)
    H, W = image.shape[:2]
    data = load_head_model(args.head_model)
    assets = HeadAssets.from_directory(args.assets) if args.assets else assets_from_model(data)
    fitter = HeadFitter(data, assets, num_shape=args.num_shape, num_expression=args.num_expression)
    pins = []
    if args.pins is not None:
        pins = pins_from_json(
            _read_json(args.pins),
            num_vertices=data.num_vertices,
            num_faces=len(fitter.faces),
            source=str(args.pins),
            image_size=(W, H),
        )
    lm, vis = read_landmarks(args.landmarks, args.head) if args.landmarks else (None, None)
    if lm is not None:
        from ..fitting.pins import PIN_RANGE

        S = float(max(W, H))
        far = np.abs(np.asarray(lm) - [W / 2, H / 2]).max(axis=1) > (PIN_RANGE + 0.5) * S
        if (far & (np.asarray(vis) > 0)).any():
            i = int(np.flatnonzero(far & (np.asarray(vis) > 0))[0])
            raise InputError(
                f"{args.landmarks}: landmark {i} lies more than {PIN_RANGE:g} image sizes "
                f"outside the {W}x{H} image"
            )
    given = len(pins) + (0 if vis is None else int((np.asarray(vis) > 0).sum()))
    if given == 0:
        names = " and ".join(str(p) for p in (args.pins, args.landmarks) if p is not None)
        raise InputError(f"{names}: no pin and no visible landmark to fit to")
    check_output_folder(args.out)  # after the inputs are read: a refused input leaves nothing
    prior = fitter.initial(W, H, focal=args.focal)
    result = fitter.fit(W, H, pins, lm, vis, prior=prior, fit_focal=args.fit_focal)
    head = fitted_head(fitter, result)
    out = {
        "image": shown_path(args.image),
        "size": [W, H],
        "heads": [fit_head_json(fitter, result, head, pins)],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.image.stem
    atomic_write_bytes(args.out / f"{stem}.json", orjson.dumps(out, option=orjson.OPT_INDENT_2))
    save_obj(args.out / f"{stem}_0.obj", head.mesh_vertices, fitter.faces)
    overlay = np.asarray(image)[..., :3].copy()
    draw_head(
        overlay,
        head.vertices,
        fitter.faces,
        head.bbox,
        head.landmarks_68,
        head.rotation_matrix,
        head.head_box,
    )
    with atomic_path(args.out / f"{stem}_overlay.png") as tmp:
        Image.fromarray(overlay).save(tmp, format="PNG")
    n = len(pins) + (0 if vis is None else int((vis > 0).sum()))
    print(
        f"{args.image}: fitted {n} points ({result.stage}, {result.iterations} steps), "
        f"RMS {result.rms_px:.2f} px -> {args.out}"
    )
    return 0
