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
   anny's 36 weighted bones, eyeballs rigid to their eye joint;
5. the 52 FaceUnits expression shapes; ``jawOpen`` keeps only what the jaw
   joint cannot do (the rigid jaw rotation is carried by ``jaw_pose``);
   ``eyeLook*`` keep their eyelid motion, gaze is carried by ``eye_pose``;
6. landmarks, vertex sets, keypoint regions and appearance
   (:mod:`dad3dheads.openhead.landmarks`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..headmodel.model import FLAME_JOINT_NAMES, HeadModelData

# the model's identity is computed by headmodel (as for FLAME); re-exported here for
# tools/build_openhead.py, which stores it as metadata["content_sha256"]
from ..headmodel.model import content_hash as content_hash
from .anny_source import AnnySource

log = logging.getLogger(__name__)

#: anny (Z up, face toward -Y) -> FLAME (Y up, face toward +Z); x stays the subject's left
ANNY_TO_FLAME = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
#: anny bone heading each of the five joints (eye joints are the eyeball centres instead)
JOINT_BONES = ("neck01", "head", "jaw", "eye.L", "eye.R")
FLAME_PARENTS = np.array([-1, 0, 1, 1, 1])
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


def fit_joint_regressor(
    verts: np.ndarray, joints: np.ndarray, support: np.ndarray, ridge: float
) -> np.ndarray:
    """Weights ``w`` (sum 1) on ``support`` vertices with ``w @ verts[:, support] ~ joints``.

    Args:
        verts: ``(N, V, 3)``.
        joints: ``(N, 3)``.
        support: ``(K,)`` vertex indices.
        ridge: Tikhonov weight toward uniform weights.

    Returns:
        ``(K,)`` weights.
    """
    A = verts[:, support, :].transpose(0, 2, 1).reshape(-1, len(support))  # (3N, K)
    b = joints.reshape(-1)
    K = len(support)
    w0 = np.full(K, 1.0 / K)
    scale = np.trace(A.T @ A) / K
    H = A.T @ A + ridge * scale * np.eye(K)
    g = A.T @ b + ridge * scale * w0
    # KKT with sum(w) = 1
    M = np.zeros((K + 1, K + 1))
    M[:K, :K] = H
    M[:K, K] = 1.0
    M[K, :K] = 1.0
    rhs = np.concatenate([g, [1.0]])
    return np.linalg.solve(M, rhs)[:K]


def _fold_weights(src: AnnySource, labels: dict[str, np.ndarray]) -> np.ndarray:
    """anny's per-bone weights folded onto the five joints (eyeballs rigid)."""
    names = src.bone_labels
    parents = src.bone_parents
    target = {names.index(b): j for j, b in enumerate(JOINT_BONES)}

    def joint_of(bone: int) -> int:
        b = bone
        while b >= 0:
            if b in target and target[b] != 0:
                return target[b]
            b = int(parents[b])
        return 0

    fold = np.zeros((len(names), 5))
    for b in range(len(names)):
        fold[b, joint_of(b)] = 1.0
    W = src.bone_weights @ fold
    # eye bones also pull eyelid skin: the eyelids follow the head, not the gaze
    eyeball = {
        3: np.union1d(labels["eye_front.L"], labels["eye_back.L"]),
        4: np.union1d(labels["eye_front.R"], labels["eye_back.R"]),
    }
    for j in (3, 4):
        others = np.setdiff1d(np.arange(len(W)), eyeball[j])
        W[others, 1] += W[others, j]
        W[others, j] = 0.0
        W[eyeball[j]] = 0.0
        W[eyeball[j], j] = 1.0
    return W / W.sum(1, keepdims=True)


def _rodrigues_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _jaw_residual(
    template: np.ndarray, weights: np.ndarray, jaw: np.ndarray, offset: np.ndarray
) -> tuple[np.ndarray, float]:
    """Best jaw rotation about +x for the ``jawOpen`` offset, and what it leaves."""
    w = weights[:, 2:3]

    def rotated(angle: float) -> np.ndarray:
        moved = (template - jaw) @ _rodrigues_x(angle).T + jaw
        return w * (moved - template)

    angles = np.linspace(0.0, 0.8, 801)
    errs = [np.square(rotated(a) - offset).sum() for a in angles]
    best = float(angles[int(np.argmin(errs))])
    return offset - rotated(best), best


def build_model(src: AnnySource, settings: BuildSettings) -> tuple[HeadModelData, dict]:
    """Stage 2: the FLAME-layout :class:`HeadModelData` (landmarks added later) and a report."""
    from .landmarks import add_topology

    labels = _vertex_label_sets(src)
    skin = labels["head"]
    V = src.neutral_vertices.shape[0]
    neutral = _to_flame(src.neutral_vertices)
    ids = _to_flame(src.identity_vertices)
    heads = _to_flame(src.identity_bone_heads)
    eyeballs = {
        "left": np.union1d(labels["eye_front.L"], labels["eye_back.L"]),
        "right": np.union1d(labels["eye_front.R"], labels["eye_back.R"]),
    }

    # 2. rigid alignment of each identity (on the skin) to the default head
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

    # 3. identity basis
    G = len(src.groups)
    mean, dirs, std, is_group, group_means = identity_basis(
        aligned.reshape(len(ids), -1), src.identity_group, G, settings.num_shape
    )
    template = mean.reshape(V, 3)
    # place the skull centre (centre of the skin's bounding box) at SKULL_CENTRE
    lo, hi = template[skin].min(0), template[skin].max(0)
    shift = SKULL_CENTRE - (lo + hi) / 2
    shift[0] = -template[skin, 0].mean()  # symmetric mesh: centre x exactly
    template = template + shift
    aligned = aligned + shift
    aligned_joints = aligned_joints + shift
    shapedirs = dirs.reshape(-1, V, 3).transpose(1, 2, 0)  # (V, 3, K)

    # 4. joints: exact eyeball centres, fitted regressors for global / neck / jaw
    jreg = np.zeros((5, V))
    rest_joints = aligned_joints.mean(0)
    errors = {}
    rng_split = np.arange(len(ids)) % 5 == 0  # every fifth sample held out
    for j in range(3):
        d = np.linalg.norm(template - rest_joints[j], axis=1)
        support = np.argsort(d, kind="stable")[: settings.regressor_support]
        w = fit_joint_regressor(
            aligned[~rng_split], aligned_joints[~rng_split, j], support, settings.regressor_ridge
        )
        jreg[j, support] = w
        pred = np.einsum("k,nkc->nc", w, aligned[rng_split][:, support])
        errors[FLAME_JOINT_NAMES[j]] = float(
            np.linalg.norm(pred - aligned_joints[rng_split, j], axis=1).mean()
        )
    for j, side in ((3, "left"), (4, "right")):
        jreg[j, eyeballs[side]] = 1.0 / len(eyeballs[side])
        errors[FLAME_JOINT_NAMES[j]] = 0.0
    weights = _fold_weights(src, labels)

    # 5. expressions
    names = list(src.expression_names)
    expr = _to_flame(src.expression_offsets)  # (E, V, 3)
    for i, name in enumerate(names):
        if name.startswith("eyeLook"):
            for side in ("left", "right"):
                expr[i, eyeballs[side]] = 0.0
    jaw_joint = jreg[2] @ template
    jo = names.index("jawOpen")
    expr[jo], jaw_angle = _jaw_residual(template, weights, jaw_joint, expr[jo])
    exprdirs = expr.transpose(1, 2, 0)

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
    metadata = {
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
            "samples": len(ids),
        },
        "expression_names": names,
        "jaw_open_angle_rad": jaw_angle,
        "joint_regressor_error_m": errors,
    }
    extras = {
        "identity_group_means": group_means,
        "identity_is_group_component": is_group.astype(np.int8),
    }
    data = add_topology(data, src, labels, extras, metadata)
    return data, {"joint_regressor_error_m": errors, "jaw_open_angle_rad": jaw_angle}
