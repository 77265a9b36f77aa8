"""Stage 2 of the open-head-model build: anny's arrays to a FLAME-layout model.

Pure numpy, deterministic (no randomness here; stage 1 samples with a fixed
seed). The steps, each documented where it happens:

1. frame: anny (Z up, face toward -Y) to FLAME (Y up, face toward +Z), metres;
2. identities rigidly aligned (rotation + translation) to the default head;
3. identity basis with AGE HANDLED EXPLICITLY: the mean of each
   (age group, gender) cell spans a small "group" subspace; PCA of the
   within-cell residuals (orthogonal to it) gives Gaussian components; both
   are scaled to one standard deviation per unit coefficient and sorted by
   variance. The cell means are stored as coefficient vectors
   (``identity_group_means``), so ``β = mean[cell] + N(0, 1)`` on the residual
   components draws a head of a given age group and gender;
4. five FLAME-like joints and their regressor, skinning weights folded from
   anny's 36 weighted bones, eyeballs rigid to their eye joint
   (:mod:`.rig`);
5. the 52 FaceUnits expression shapes; ``jawOpen`` keeps only what the jaw
   joint cannot do (the rigid jaw rotation is carried by ``jaw_pose``);
   ``eyeLook*`` keep their eyelid motion, gaze is carried by ``eye_pose``;
6. landmarks, vertex sets, keypoint regions and appearance
   (:mod:`.topology`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from dad3dheads.headmodel.model import FLAME_JOINT_NAMES, HeadModelData

# the model's identity is computed by headmodel (as for FLAME); re-exported here for
# tools/build_openhead.py, which stores it as metadata["content_sha256"]
from dad3dheads.headmodel.model import content_hash as content_hash

from .anny_source import AnnySource
from .rig import FLAME_PARENTS, JOINT_BONES, fold_weights, jaw_residual, joint_regressor

log = logging.getLogger(__name__)

#: anny (Z up, face toward -Y) -> FLAME (Y up, face toward +Z); x stays the subject's left
ANNY_TO_FLAME = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
#: DAD-3DNet rotates about v + [0, 0, 0.05]; we put the skull centre there
SKULL_CENTRE = np.array([0.0, 0.0, -0.05])


@dataclass(frozen=True)
class BuildSettings:
    num_shape: int = 120
    regressor_support: int = 200
    regressor_ridge: float = 1e-3


def _to_flame(points: np.ndarray) -> np.ndarray:
    return points @ ANNY_TO_FLAME.T


def _rigid_align(source: np.ndarray, target: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Rotation + translation (no scale) of ``source`` (V, 3) fitted on ``idx`` to ``target``."""
    s, t = source[idx], target[idx]
    ms, mt = s.mean(0), t.mean(0)
    U, _, Vt = np.linalg.svd((s - ms).T @ (t - mt))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt  # row-vector form: aligned = (x - ms) @ R + mt
    return (source - ms) @ R + mt


def _vertex_label_sets(src: AnnySource) -> dict[str, np.ndarray]:
    out = {}
    for label, mask in src.face_labels.items():
        out[label] = np.unique(src.faces[mask])
    return out


def _fix_sign(vectors: np.ndarray) -> np.ndarray:
    """Make each row's largest-magnitude entry positive (reproducible component signs)."""
    idx = np.abs(vectors).argmax(axis=1)
    signs = np.sign(vectors[np.arange(len(vectors)), idx])
    signs[signs == 0] = 1.0
    return vectors * signs[:, None]


def identity_basis(
    X: np.ndarray, group: np.ndarray, num_groups: int, num_components: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The age-aware identity basis.

    Args:
        X: ``(N, D)`` aligned, flattened identities.
        group: ``(N,)`` cell index of each.
        num_groups: number of cells ``G``.
        num_components: total components ``K`` (group ones included).

    Returns:
        ``mean (D,)``, ``dirs (K, D)`` (one std per unit), ``std (K,)``,
        ``is_group (K,)`` bool, ``group_means (G, K)`` coefficients.
    """
    cell_means = np.stack([X[group == g].mean(0) for g in range(num_groups)])
    mean = cell_means.mean(0)  # every cell weighs the same
    D = cell_means - mean
    # group subspace: PCA of the cell means (rank G - 1)
    _U, S, Vt = np.linalg.svd(D, full_matrices=False)
    rank = int((S[0] * 1e-9 < S).sum())
    g_dirs = _fix_sign(Vt[:rank])
    g_std = S[:rank] / np.sqrt(num_groups)
    # within-cell residuals, with the group subspace projected out
    R = X - cell_means[group]
    R = R - (R @ g_dirs.T) @ g_dirs
    n_res = num_components - rank
    _, S2, Vt2 = np.linalg.svd(R, full_matrices=False)
    r_dirs = _fix_sign(Vt2[:n_res])
    r_std = S2[:n_res] / np.sqrt(len(X) - 1)
    dirs = np.concatenate([g_dirs, r_dirs])
    std = np.concatenate([g_std, r_std])
    is_group = np.concatenate([np.ones(rank, bool), np.zeros(n_res, bool)])
    order = np.argsort(-std, kind="stable")
    dirs, std, is_group = dirs[order], std[order], is_group[order]
    group_means = (D @ dirs.T) / std  # coefficients of each cell mean
    explained = (std[~is_group] ** 2).sum() / ((S2**2).sum() / (len(X) - 1))
    log.info(
        "identity basis: %d group + %d residual components; residual variance kept %.4f",
        rank,
        n_res,
        explained,
    )
    return mean, dirs * std[:, None], std, is_group, group_means


def _eyeball_sets(labels: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Vertices of each eyeball (front and back halves), by the subject's side."""
    return {
        "left": np.union1d(labels["eye_front.L"], labels["eye_back.L"]),
        "right": np.union1d(labels["eye_front.R"], labels["eye_back.R"]),
    }


def _align_identities(
    src: AnnySource,
    ids: np.ndarray,
    heads: np.ndarray,
    neutral: np.ndarray,
    skin: np.ndarray,
    eyeballs: dict[str, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Step 2: each identity rigidly aligned (on the skin) to the default head.

    The first three joints' bone heads move with their identity's alignment;
    the eye joints are the aligned eyeballs' centres.

    Returns:
        ``aligned (N, V, 3)`` vertices and ``aligned_joints (N, 5, 3)``.
    """
    V = len(neutral)
    aligned = np.empty_like(ids)
    aligned_joints = np.empty((len(ids), 5, 3))
    bone_idx = [src.bone_labels.index(b) for b in JOINT_BONES[:3]]
    for n in range(len(ids)):
        both = np.concatenate([ids[n], heads[n][bone_idx]])
        out = _rigid_align(both, np.concatenate([neutral, neutral[:3]]), skin)
        aligned[n] = out[:V]
        aligned_joints[n, :3] = out[V:]
        aligned_joints[n, 3] = aligned[n, eyeballs["left"]].mean(0)
        aligned_joints[n, 4] = aligned[n, eyeballs["right"]].mean(0)
    return aligned, aligned_joints


def _skull_centre_shift(template: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """The translation that puts the skull centre (centre of the skin's bounding box)
    at :data:`SKULL_CENTRE`; x centres the symmetric mesh exactly instead."""
    lo, hi = template[skin].min(0), template[skin].max(0)
    shift = SKULL_CENTRE - (lo + hi) / 2
    shift[0] = -template[skin, 0].mean()  # symmetric mesh: centre x exactly
    return shift


def _expressions(
    src: AnnySource,
    template: np.ndarray,
    weights: np.ndarray,
    jreg: np.ndarray,
    eyeballs: dict[str, np.ndarray],
) -> tuple[list[str], np.ndarray, float]:
    """Step 5: the expression shapes, less what the jaw and eye joints carry.

    ``eyeLook*`` lose their eyeball motion (gaze is ``eye_pose``) and keep the
    eyelids'; ``jawOpen`` loses the best rigid jaw rotation (``jaw_pose``).

    Returns:
        the names, ``exprdirs (V, 3, E)`` and the jaw angle removed from ``jawOpen``.
    """
    names = list(src.expression_names)
    expr = _to_flame(src.expression_offsets)  # (E, V, 3)
    for i, name in enumerate(names):
        if name.startswith("eyeLook"):
            for side in ("left", "right"):
                expr[i, eyeballs[side]] = 0.0
    jaw_joint = jreg[2] @ template
    jo = names.index("jawOpen")
    expr[jo], jaw_angle = jaw_residual(template, weights, jaw_joint, expr[jo])
    return names, expr.transpose(1, 2, 0), jaw_angle


def _build_metadata(
    src: AnnySource,
    settings: BuildSettings,
    std: np.ndarray,
    is_group: np.ndarray,
    names: list[str],
    jaw_angle: float,
    errors: dict[str, float],
) -> dict[str, Any]:
    """The model file's metadata: provenance, frame, shape basis and build measurements."""
    return {
        "name": "dad3dheads open head model",
        "licence": "CC0-1.0 (derived from MakeHuman / MPFB2 and FaceUnits assets, CC0); "
        "built with anny (Apache-2.0)",
        "inputs": src.versions,
        "frame": "FLAME: metres, y up, face toward +z; skull centre at (0, 0, -0.05)",
        "shape": {
            "components": int(settings.num_shape),
            "group_components": int(is_group.sum()),
            "std_m": std.tolist(),
            "is_group_component": is_group.tolist(),
            "groups": list(src.groups),
            "samples": len(src.identity_vertices),
        },
        "expression_names": names,
        "jaw_open_angle_rad": jaw_angle,
        "joint_regressor_error_m": errors,
    }


def build_model(src: AnnySource, settings: BuildSettings) -> tuple[HeadModelData, dict]:
    """Stage 2: the FLAME-layout :class:`HeadModelData` (landmarks added later) and a report."""
    from .topology import add_topology

    labels = _vertex_label_sets(src)
    skin = labels["head"]
    V = src.neutral_vertices.shape[0]
    # 1. frame
    neutral = _to_flame(src.neutral_vertices)
    ids = _to_flame(src.identity_vertices)
    heads = _to_flame(src.identity_bone_heads)
    eyeballs = _eyeball_sets(labels)
    # 2. rigid alignment
    aligned, aligned_joints = _align_identities(src, ids, heads, neutral, skin, eyeballs)
    # 3. identity basis, skull centre at SKULL_CENTRE
    G = len(src.groups)
    mean, dirs, std, is_group, group_means = identity_basis(
        aligned.reshape(len(ids), -1), src.identity_group, G, settings.num_shape
    )
    template = mean.reshape(V, 3)
    shift = _skull_centre_shift(template, skin)
    template = template + shift
    aligned = aligned + shift
    aligned_joints = aligned_joints + shift
    shapedirs = dirs.reshape(-1, V, 3).transpose(1, 2, 0)  # (V, 3, K)
    # 4. joints and skinning weights
    jreg, errors = joint_regressor(
        template,
        aligned,
        aligned_joints,
        eyeballs,
        settings.regressor_support,
        settings.regressor_ridge,
    )
    weights = fold_weights(src, labels)
    # 5. expressions
    names, exprdirs, jaw_angle = _expressions(src, template, weights, jreg, eyeballs)

    data = HeadModelData(
        name="open",
        v_template=template,
        shapedirs=shapedirs,
        exprdirs=exprdirs,
        posedirs=np.zeros((V, 3, 36)),
        j_regressor=jreg,
        lbs_weights=weights,
        parents=FLAME_PARENTS.copy(),
        faces=src.faces.astype(np.int64),
        joint_names=FLAME_JOINT_NAMES,
    )
    data.validate()
    metadata = _build_metadata(src, settings, std, is_group, names, jaw_angle, errors)
    extras = {
        "identity_group_means": group_means,
        "identity_is_group_component": is_group.astype(np.int8),
    }
    # 6. landmarks, vertex sets, keypoint regions and appearance
    data = add_topology(data, src, labels, extras, metadata)
    return data, {"joint_regressor_error_m": errors, "jaw_open_angle_rad": jaw_angle}
