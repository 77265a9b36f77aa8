"""``dad3d assets check``: which licensed assets were found, and what is missing."""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from ..defaults import ASSETS_ENV, FLAME_ENV

FLAME_HELP = (
    "FLAME is licensed and cannot be shipped: register at https://flame.is.tue.mpg.de, download "
    "FLAME 2020 (generic_model.pkl) or FLAME 2023 (flame2023.pkl / flame2023_Open.pkl), then "
    f"pass --flame PATH or set {FLAME_ENV}=PATH"
)
ASSETS_HELP = (
    "the authors' FLAME index files (CC BY-NC-SA 4.0) are in their release: clone "
    "https://github.com/PinataFarms/DAD-3DHeads and pass --assets "
    f"DAD-3DHeads/model_training/model/static or set {ASSETS_ENV}"
)


def register(sub: Any) -> None:
    p = sub.add_parser("assets", help="check the licensed assets (FLAME, index files)")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True
    c = verbs.add_parser(
        "check",
        help="report what was found (with shapes) and what is missing",
        description="Check a FLAME model and the authors' index files. Without options, "
        f"the paths in {FLAME_ENV} and {ASSETS_ENV} are checked. Exit status 0 when "
        "everything asked for is valid.",
    )
    c.add_argument("--flame", metavar="PATH", help=f"FLAME pickle (default: ${FLAME_ENV})")
    c.add_argument("--assets", metavar="DIR", help=f"index-file directory (default: ${ASSETS_ENV})")
    c.add_argument("--json", action="store_true", help="print a JSON report instead")
    c.set_defaults(func=run_check)


def _check_flame(path: str) -> dict[str, Any]:
    from ..headmodel import HeadModelFileError, load_flame_pickle
    from ..headmodel.model import MODEL_ARRAYS

    try:
        data = load_flame_pickle(path)
    except HeadModelFileError as exc:
        return {"path": path, "ok": False, "error": str(exc)}
    shapes = {key: list(getattr(data, key).shape) for key in MODEL_ARRAYS if key != "parents"}
    return {"path": path, "ok": True, "joints": list(data.joint_names), "shapes": shapes}


def _check_assets(path: str) -> dict[str, Any]:
    from ..headmodel import HeadAssets, HeadModelFileError

    try:
        a = HeadAssets.from_directory(path)
    except HeadModelFileError as exc:
        return {"path": path, "ok": False, "error": str(exc)}
    shapes: dict[str, list[int]] = {"faces": list(a.faces.shape)}
    shapes.update({f"vertex_set:{k}": list(v.shape) for k, v in a.vertex_sets.items()})
    shapes["landmarks_68"] = [len(a.landmarks_68)]
    if a.contour_rows is not None:
        shapes["dynamic_contour"] = list(a.contour_rows.face_index.shape)
    shapes["keypoints_191"] = list(a.keypoints_191.shape) if a.keypoints_191 is not None else []
    shapes["keypoints_445"] = list(a.keypoints_445.shape) if a.keypoints_445 is not None else []
    return {"path": path, "ok": True, "shapes": shapes}


def run_check(args: argparse.Namespace) -> int:
    report: dict[str, Any] = {}
    flame_path = args.flame or os.environ.get(FLAME_ENV)
    assets_path = args.assets or os.environ.get(ASSETS_ENV)
    report["flame"] = _check_flame(flame_path) if flame_path else {"ok": None, "help": FLAME_HELP}
    report["assets"] = (
        _check_assets(assets_path) if assets_path else {"ok": None, "help": ASSETS_HELP}
    )
    if report["flame"].get("ok") and report["assets"].get("ok"):
        n_model = report["flame"]["shapes"]["v_template"][0]
        if n_model != 5023:
            report["assets"]["ok"] = False
            report["assets"]["error"] = (
                f"the index files address FLAME's 5023 vertices, the model has {n_model}"
            )
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for name, r in report.items():
            label = {"flame": "FLAME model", "assets": "index files"}[name]
            if r["ok"] is None:
                print(f"[missing] {label}: not given. {r['help']}")
            elif r["ok"]:
                print(f"[ok]      {label}: {r['path']}")
                for key, shape in r["shapes"].items():
                    print(f"            {key:24s} {tuple(shape)}")
            else:
                print(f"[error]   {label}: {r['error']}")
                print(f"            {FLAME_HELP if name == 'flame' else ASSETS_HELP}")
    return 1 if any(r["ok"] is False for r in report.values()) else 0
