"""``dad3d benchmark landmarks``: predict on real photos with 68-point ground truth, then score.

Prediction is ``dad3d predict``'s, with its defaults (detection, flip and
shift averaging, fused landmarks) unless told otherwise; the detected face
that overlaps the annotated one is scored (``inference.detector.match_face``),
a face the detector misses is counted. ``--gt-box`` gives the network the
face box that the ground-truth landmarks imply instead
(``data.boxes.landmarks_to_face_box``), so nothing is missed. Scoring and
reports: :mod:`dad3dheads.benchmark.landmarks`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..defaults import LANDMARK_SOURCES, SHIFT_RANGE
from ..errors import InputError
from ._args import (
    add_aflw_split,
    add_jaw_choice,
    add_landmark_protocol,
    check_output_folder,
    float_in,
    int_at_least,
)

if TYPE_CHECKING:
    import numpy as np

    from ..benchmark.landmarks import LandmarkBenchmarkResult, LandmarkPrediction
    from ..data.landmarks2d import LandmarkSample
    from ..inference import Predictor


def register(verbs: Any) -> None:
    lm = verbs.add_parser(
        "landmarks",
        help="real photos with 68 ground-truth landmarks (and pose): predict, then NME by "
        "yaw band, pose MAE, misses",
        description="Runs dad3d predict's pipeline on every image and scores the annotated "
        "face: 68-point and inner-51 NME over the ground truth's 68-point box sqrt(w h) (and "
        "over the inter-ocular distance), per yaw band, pose MAE in the AFLW2000-3D convention "
        "(faces beyond +-99 deg left out), misses counted. Without pose labels the reference "
        "pose is that of the head model fitted to the ground-truth landmarks.",
    )
    lm.add_argument("--gt", type=Path, required=True, help="JSON file, or folder of .pts / .mat")
    lm.add_argument("--images", type=Path, help="the images' folder when not beside the GT")
    lm.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output folder: results.json, per_sample.csv, tables.md, plots",
    )
    add_landmark_protocol(lm)
    add_aflw_split(lm, "score")
    lm.add_argument("--checkpoint", help="a dad3d checkpoint or a shipped model's name (synthetic)")
    lm.add_argument("--gt-box", action="store_true", help="boxes from the GT landmarks")
    lm.add_argument("--no-flip", action="store_true", help="no mirror-image averaging")
    lm.add_argument(
        "--shift",
        type=float_in(*SHIFT_RANGE, "a number of crop pixels"),
        help="test-time shift, crop px (default: predict's)",
    )
    lm.add_argument(
        "--landmarks",
        choices=LANDMARK_SOURCES,
        default="fused",
        help="the 68 landmarks from the mesh, the landmark head, or their mean (default)",
    )
    lm.add_argument(
        "--pose-frame",
        choices=["camera", "view"],
        default="camera",
        help="score rotation_matrix (camera, predict's euler_deg) or rotation_matrix_view",
    )
    lm.add_argument(
        "--stability",
        type=int_at_least(0),
        default=0,
        metavar="K",
        help="also run each face mirrored and with K jittered boxes: pose consistency",
    )
    lm.add_argument("--limit", type=int_at_least(1), help="only the first N faces")
    lm.add_argument(
        "--batch-size", type=int_at_least(1), default=16, help="images per network call"
    )
    add_jaw_choice(lm)
    lm.add_argument("--no-progress", action="store_true", help="no progress bar")
    lm.set_defaults(func=run_landmarks)


def _fitted_poses(samples: list[Any]) -> list[dict[str, float]]:
    """The face-frame pose of the open head model fitted to each face's GT landmarks (jaw
    line at weight 0.25: a 2D dataset's jaw follows the silhouette, the model's does not)."""
    import numpy as np
    import torch

    from ..fitting import fitted_rotations
    from ..headmodel import assets_from_model, load_head_model
    from ..headmodel.frame import face_frame
    from ..inference.stability import aflw_euler_deg

    data = load_head_model("open")
    assets = assets_from_model(data)
    template = torch.as_tensor(np.asarray(data.v_template, np.float64))[None]
    faces = torch.as_tensor(np.asarray(assets.faces, np.int64))
    A = face_frame(assets.landmarks_68.apply(template, faces)[0].numpy())
    pts = torch.as_tensor(np.stack([s.landmarks for s in samples]))
    w = torch.ones(len(samples), 68, dtype=torch.float64)
    w[:, :17] = 0.25
    for i, s in enumerate(samples):
        if s.visible is not None:
            w[i] *= torch.as_tensor(s.visible, dtype=torch.float64)
    return [aflw_euler_deg(R.numpy() @ A.T) for R in fitted_rotations(data, assets, pts, w)]


def run_landmarks(args: argparse.Namespace) -> int:
    """Predict on every face of ``--gt``, score against the ground truth, write the
    reports and print the summary."""
    from ..benchmark.landmarks import score_landmarks, write_landmark_report
    from ..data.landmarks2d import load_landmark_dataset
    from ..inference import Predictor, resolve_checkpoint

    check_output_folder(args.out)
    samples = load_landmark_dataset(args.protocol, args.gt, args.images, args.split)
    if args.gt_box and any(s.visible is not None and not s.visible.all() for s in samples):
        raise InputError(
            f"{args.gt}: --gt-box needs all 68 points of every face; this set has faces "
            "with some points missing (their box is not the face's)"
        )
    if args.limit:
        samples = samples[: args.limit]
    predictor = Predictor.load(
        resolve_checkpoint(args.checkpoint),  # a file: the flags' settings, not a preset's
        flip=not args.no_flip,
        shift=args.shift,
        landmarks=args.landmarks,
        jaw=args.jaw,
        batch_size=max(16, args.batch_size),
        torch_threads=1,  # the command owns its process: torch on one thread
        device="cpu",
    )
    predictions, stab_rows = _predict_all(args, predictor, samples)
    refs, source = _reference_poses(args, samples)
    settings = {
        "protocol": args.protocol,
        "gt": str(args.gt),
        "checkpoint": args.checkpoint or "shipped default",
        "boxes": "from the GT landmarks" if args.gt_box else "face detector",
        "flip": not args.no_flip,
        "shift": predictor.shift,
        "landmarks": args.landmarks,
        "pose_frame": args.pose_frame,
    }
    res = score_landmarks(samples, predictions, refs, reference_source=source, settings=settings)
    if stab_rows:
        from ..inference.stability import stability_summary

        res.extra["pose stability"] = stability_summary(stab_rows, args.stability)
    paths = write_landmark_report(res, args.out)
    _print_summary(res, source, paths)
    return 0


def _predict_all(
    args: argparse.Namespace, predictor: Predictor, samples: list[LandmarkSample]
) -> tuple[list[LandmarkPrediction | None], list[dict[str, float]]]:
    """Per sample, the prediction of the detected face that overlaps the annotated one
    (``None``: missed), in batches of ``--batch-size`` images; with ``--stability``,
    also the pose-consistency rows of the faces found
    (:func:`~dad3dheads.inference.stability.pose_stability`)."""
    import numpy as np
    from tqdm import tqdm

    from ..benchmark.landmarks import LandmarkPrediction
    from ..data.boxes import landmarks_to_face_box
    from ..data.images import load_rgb
    from ..inference.detector import Detection, match_face
    from ..inference.stability import aflw_euler_deg, pose_stability

    use_view = args.pose_frame == "view"

    def rotation_of(head: Any) -> np.ndarray:
        return head.pose_rotation(view=use_view)  # the face frame's pose

    predictions: list[LandmarkPrediction | None] = []
    stab_rows: list[dict[str, float]] = []
    rng = np.random.default_rng(0)
    chunks = range(0, len(samples), args.batch_size)
    for start in tqdm(
        chunks, desc="predict", unit="batch", disable=True if args.no_progress else None
    ):
        batch = samples[start : start + args.batch_size]
        # the stored pixels: the ground truth's coordinates are in them (no EXIF turn)
        images = [load_rgb(s.image, exif_orientation=False) for s in batch]
        gt_boxes = [landmarks_to_face_box(s.landmarks) for s in batch]
        results = predictor.predict_many(
            images, [[b] for b in gt_boxes] if args.gt_box else None, [str(s.image) for s in batch]
        )
        heads = []
        for s, found in zip(batch, results, strict=True):
            dets = [Detection(h.bbox, h.score) for h in found.heads]
            det = match_face(dets, s.landmarks, visible=s.visible)
            head = None if det is None else found.heads[dets.index(det)]
            heads.append(head)
            predictions.append(
                None
                if head is None
                else LandmarkPrediction(
                    head.landmarks_68, aflw_euler_deg(rotation_of(head)), head.landmarks_68_3d
                )
            )
        if args.stability:
            stab_rows += pose_stability(predictor, images, heads, args.stability, rng, rotation_of)
    return predictions, stab_rows


def _reference_poses(
    args: argparse.Namespace, samples: list[LandmarkSample]
) -> tuple[Sequence[dict[str, float] | None], str]:
    """The poses to score against and what they are: the dataset's own when it has them
    (AFLW2000-3D, or every sample labelled), else the fitted head model's."""
    refs: Sequence[dict[str, float] | None]
    if args.protocol == "aflw2000-3d" or all(s.pose_deg is not None for s in samples):
        refs, source = [s.pose_deg for s in samples], "dataset"
    elif all(s.pose_deg is not None or s.yaw_deg is not None for s in samples):
        refs, source = [s.pose_deg for s in samples], "dataset (yaw label alone)"
    else:
        refs, source = _fitted_poses(samples), "fit (open head model to the GT landmarks)"
    return refs, source


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f} %"


def _print_summary(res: LandmarkBenchmarkResult, source: str, paths: list[Path]) -> None:
    """The scores' summary: NME and pose MAE overall, NME 51 per yaw band, the extra
    blocks (pose stability), then the files written."""
    o = res.overall
    print(
        f"{res.counts['samples']} faces, {res.counts['missed']} missed: NME 68 {o['nme68']:.2f} %, "
        f"inner 51 {o['nme51']:.2f} % (box); pose MAE "
        + (f"{o['pose_mae']:.2f} deg" if o["pose_mae"] is not None else "n/a")
        + f" against the {source} pose"
    )
    for name, band in res.bands.items():
        if band["samples"]:
            print(
                f"  |yaw| {name}: {int(band['samples'])} faces, NME 68 {_pct(band['nme68'])}, "
                f"NME 51 {_pct(band['nme51'])}, yaw MAE "
                + (f"{band['yaw_mae']:.2f} deg" if band["yaw_mae"] is not None else "n/a")
            )
    for block in res.extra.values():
        print("  " + ", ".join(f"{k} {v:.2f}" for k, v in block.items()))
    for p in paths:
        print(f"wrote {p}")
