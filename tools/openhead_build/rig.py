"""Steps 4 and 5 of the open-head-model build: the five-joint rig.

Five FLAME-like joints (global / neck, head, jaw, both eyes): a regressor
from the template's vertices to the joints, anny's skinning weights folded
from its weighted bones onto the five joints (eyeballs rigid to their eye
joint), and the jaw rotation that the ``jawOpen`` expression is relieved of
(the rig's ``jaw_pose`` carries it). Pure numpy; :mod:`.build`
calls these in order.
"""

from __future__ import annotations

import numpy as np

from dad3dheads.headmodel.model import FLAME_JOINT_NAMES

from .anny_source import AnnySource

__all__ = [
    "FLAME_PARENTS",
    "JOINT_BONES",
    "fit_joint_regressor",
    "fold_weights",
    "jaw_residual",
    "joint_regressor",
]

#: anny bone heading each of the five joints (eye joints are the eyeball centres instead)
JOINT_BONES = ("neck01", "head", "jaw", "eye.L", "eye.R")
FLAME_PARENTS = np.array([-1, 0, 1, 1, 1])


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


def joint_regressor(
    template: np.ndarray,
    aligned: np.ndarray,
    aligned_joints: np.ndarray,
    eyeballs: dict[str, np.ndarray],
    support_size: int,
    ridge: float,
) -> tuple[np.ndarray, dict[str, float]]:
    """The ``(5, V)`` joint regressor and its held-out error per joint (metres).

    Global / neck / jaw are fitted (:func:`fit_joint_regressor`, Tikhonov
    weight ``ridge``) on the ``support_size`` template vertices nearest each
    rest joint, every fifth identity held out to measure the error; the eye
    joints are the exact eyeball centres (error 0).
    """
    V = len(template)
    jreg = np.zeros((5, V))
    rest_joints = aligned_joints.mean(0)
    errors = {}
    rng_split = np.arange(len(aligned)) % 5 == 0  # every fifth sample held out
    for j in range(3):
        d = np.linalg.norm(template - rest_joints[j], axis=1)
        support = np.argsort(d, kind="stable")[:support_size]
        w = fit_joint_regressor(aligned[~rng_split], aligned_joints[~rng_split, j], support, ridge)
        jreg[j, support] = w
        pred = np.einsum("k,nkc->nc", w, aligned[rng_split][:, support])
        errors[FLAME_JOINT_NAMES[j]] = float(
            np.linalg.norm(pred - aligned_joints[rng_split, j], axis=1).mean()
        )
    for j, side in ((3, "left"), (4, "right")):
        jreg[j, eyeballs[side]] = 1.0 / len(eyeballs[side])
        errors[FLAME_JOINT_NAMES[j]] = 0.0
    return jreg, errors


def fold_weights(src: AnnySource, labels: dict[str, np.ndarray]) -> np.ndarray:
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
    """The rotation matrix by ``angle`` (radians) about +x."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def jaw_residual(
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
