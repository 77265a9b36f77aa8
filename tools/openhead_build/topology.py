"""Step 6 of the open-head-model build: landmarks, vertex sets, regions and appearance.

Everything here is chosen once, on the template (the mean head), and stored
in the model file as extras, so :class:`~dad3dheads.headmodel.HeadAssets`
serves this model exactly as it serves FLAME:

* named vertex sets (head, face, skin, eyeballs, cavities, neck, lips) from
  anny's face labels, the skinning weights and the MPFB region masks;
* the 68 landmarks (:mod:`.landmarks`) and the 191
  keypoints by region (:mod:`.keypoint_regions`);
* the UVs and the per-vertex MPFB masks that the procedural appearance
  (:mod:`dad3dheads.openhead.appearance`) paints with.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from dad3dheads.headmodel.assets import (
    HeadAssets,
    LandmarkEmbedding,
    assets_to_extras,
)
from dad3dheads.headmodel.model import HeadModelData

from .keypoint_regions import keypoint_regions_191
from .landmarks import choose_landmarks
from .surface import Point, SurfaceTools

if TYPE_CHECKING:
    from .anny_source import AnnySource

__all__ = ["NECK_WEIGHT", "add_topology", "vertex_mask_values"]

#: skin vertices with more skinning weight than this on the root joint are "neck"
NECK_WEIGHT = 0.3
#: the MPFB masks stored per vertex as ``appearance:<name>``
APPEARANCE_MASKS = ("lips", "eyelids", "face", "ears")


def vertex_mask_values(
    data_uv: np.ndarray,
    faces_uv: np.ndarray,
    faces: np.ndarray,
    mask: np.ndarray,
    num_vertices: int,
) -> np.ndarray:
    """Per-vertex value (0..1) of a UV mask image (v up), averaged over the vertex's corners."""
    H, W = mask.shape
    acc = np.zeros(num_vertices)
    cnt = np.zeros(num_vertices)
    uv = data_uv[faces_uv.reshape(-1)]
    col = np.clip(np.round(uv[:, 0] * W).astype(int), 0, W - 1)
    row = np.clip(np.round((1 - uv[:, 1]) * H).astype(int), 0, H - 1)
    vals = mask[row, col] / 255.0
    np.add.at(acc, faces.reshape(-1), vals)
    np.add.at(cnt, faces.reshape(-1), 1)
    return acc / np.maximum(cnt, 1)


def _surface_tools(data: HeadModelData, src: AnnySource) -> SurfaceTools:
    """Surface queries on the template's skin faces, mirrored through anny's default head.

    anny's default head is symmetric: it fixes the left/right vertex pairing
    (the template, a mean of aligned identities, is only nearly symmetric).
    """
    skin_faces = np.nonzero(src.face_labels["head"])[0]
    # anny (Z up, face toward -Y) -> FLAME (Y up, face toward +Z), as in build.ANNY_TO_FLAME
    reference = src.neutral_vertices @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T
    return SurfaceTools(data.v_template, data.faces, skin_faces, mirror_reference=reference)


def _vertex_masks(src: AnnySource, num_vertices: int) -> dict[str, np.ndarray]:
    """Every MPFB UV mask of ``src`` sampled per vertex (name -> ``(V,)`` in 0..1)."""
    return {
        name: vertex_mask_values(src.uv, src.faces_uv, src.faces, img, num_vertices)
        for name, img in src.masks.items()
    }


def _vertex_sets(
    data: HeadModelData, labels: dict[str, np.ndarray], masks: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """The model's named vertex sets.

    ``head`` is the skin without the neck (vertices skinned mostly to the root
    joint); ``face`` is the part of it inside the MPFB face mask and outside
    the ears mask (no ears, no neck), which is also where the jaw contour is
    looked for; ``lips`` is the skin inside the MPFB lips mask.
    """
    skin = labels["head"]
    eyes = {
        "left": np.union1d(labels["eye_front.L"], labels["eye_back.L"]),
        "right": np.union1d(labels["eye_front.R"], labels["eye_back.R"]),
    }
    neck = data.lbs_weights[:, 0] > NECK_WEIGHT
    lips = skin[masks["lips"][skin] > 0.5]
    head_set = skin[~neck[skin]]
    face_set = head_set[(masks["face"][head_set] > 0.5) & (masks["ears"][head_set] < 0.2)]
    return {
        "head": head_set,
        "face": face_set,
        "skin": skin,
        "eyeballs": np.union1d(eyes["left"], eyes["right"]),
        "left_eyeball": eyes["left"],
        "right_eyeball": eyes["right"],
        "mouth_cavity": np.union1d(labels["mouth_cavity"], labels["tongue"]),
        "eye_cavities": np.union1d(labels["eye_cavity.L"], labels["eye_cavity.R"]),
        "neck": skin[neck[skin]],
        "lips": lips,
    }


def _landmark_inputs(
    v: np.ndarray, labels: dict[str, np.ndarray], vertex_sets: dict[str, np.ndarray]
) -> dict[str, Any]:
    """What :func:`~.landmarks.choose_landmarks` starts from.

    The centres locate the right eye's and the mouth's openings; the lips
    vertices give the outer lip border; the jaw contour is the frontal outline
    of the MPFB face region (the ``face`` vertex set: no ears, no neck).
    """
    return {
        "centres": {
            "right_eye": v[vertex_sets["right_eyeball"]].mean(0),
            "mouth": v[labels["mouth_cavity"]].mean(0),
        },
        "lips_vertices": vertex_sets["lips"],
        "contour_candidates": vertex_sets["face"],
    }


def _embedding(lmk: list[Point]) -> LandmarkEmbedding:
    """The landmarks' surface points as a :class:`LandmarkEmbedding`."""
    return LandmarkEmbedding(
        face_index=np.array([p[0] for p in lmk], np.int64),
        barycentric=np.array([p[1] for p in lmk]),
    )


def _topology_extras(
    extras: dict[str, np.ndarray],
    assets: HeadAssets,
    src: AnnySource,
    masks: dict[str, np.ndarray],
) -> dict[str, np.ndarray]:
    """``extras`` plus the assets, the UVs and the per-vertex appearance masks."""
    extras = dict(extras)
    extras.update(assets_to_extras(assets))
    extras["uv"] = src.uv.astype(np.float32)
    extras["faces_uv"] = src.faces_uv.astype(np.int32)
    for name in APPEARANCE_MASKS:
        extras[f"appearance:{name}"] = masks[name].astype(np.float32)
    return extras


def _landmark_metadata(
    metadata: dict[str, Any], tools: SurfaceTools, lmk: list[Point]
) -> dict[str, Any]:
    """``metadata`` plus the template's outer and inner eye-corner distances (metres)."""
    positions = np.stack([tools.position(p) for p in lmk])
    metadata = dict(metadata)
    metadata["landmarks"] = {
        "outer_eye_corner_distance_m": float(np.linalg.norm(positions[36] - positions[45])),
        "inner_eye_corner_distance_m": float(np.linalg.norm(positions[39] - positions[42])),
    }
    return metadata


def add_topology(
    data: HeadModelData,
    src: AnnySource,
    labels: dict[str, np.ndarray],
    extras: dict[str, np.ndarray],
    metadata: dict[str, Any],
) -> HeadModelData:
    """Choose landmarks, vertex sets, regions and appearance; store them as extras."""
    V = len(data.v_template)
    tools = _surface_tools(data, src)
    masks = _vertex_masks(src, V)
    vertex_sets = _vertex_sets(data, labels, masks)
    info = _landmark_inputs(data.v_template, labels, vertex_sets)
    lmk = choose_landmarks(tools, info)
    regions = keypoint_regions_191(tools, lmk, info, vertex_sets["head"])
    assets = HeadAssets(
        num_vertices=V,
        faces=data.faces,
        vertex_sets=vertex_sets,
        landmarks_68=_embedding(lmk),
        keypoints_191=np.concatenate(list(regions.values())),
        regions_191=regions,
    )
    extras = _topology_extras(extras, assets, src, masks)
    metadata = _landmark_metadata(metadata, tools, lmk)
    return replace(data, extras=extras, metadata=metadata)
