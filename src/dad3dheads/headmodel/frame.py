"""The face frame: a head's zero rotation defined by its own 68 landmarks.

A head model's axes are whatever its authors chose (the open model's come from a
standing MakeHuman body, FLAME's from its scans), so "pitch 0" of a rotation in
model axes means a different head posture for each model. The reported pose is
instead that of the **face frame**, built from the model's mean 68 landmarks in
model space (docs/conventions.md §7):

* ``z`` (forward): the normal of the least-squares plane of the 51 inner landmarks
  (brows, nose, eyes, mouth), on the side the nose tip is;
* ``x`` (the subject's left to right as seen in a frontal photo, as the model's
  own x): the direction from the right outer eye corner (36) to the left one
  (45), made orthogonal to ``z``;
* ``y = z x x`` (up).

A head is frontal, pitch, yaw and roll 0, when its face frame is aligned with the
camera's (its inner-landmark plane parallel to the image, eye line level). The
same rule applied to another model's mean landmarks (a 3DMM such as the Basel
Face Model behind AFLW2000-3D and 300W-LP) gives that model's frame, so poses
measured against either are comparable without any constant fitted to a
benchmark (:func:`frame_adapter`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["face_frame", "frame_adapter", "model_face_frame"]

#: the 51 inner landmarks (iBUG 17-67), the eye corners that fix x, the nose tip
INNER = np.arange(17, 68)
RIGHT_EYE_OUTER, LEFT_EYE_OUTER, NOSE_TIP = 36, 45, 30


def face_frame(landmarks: np.ndarray) -> np.ndarray:
    """The face frame ``A`` ``(3, 3)`` of 68 model-space landmarks ``(68, 3)``: its rows
    are the frame's x, y and z axes in model coordinates (module docstring), so a
    model point ``v`` has face-frame coordinates ``A v`` and a model rotation ``R``
    (camera from model) is the face-frame rotation ``R A^T``.

    Raises ``ValueError`` for points that do not span a plane or whose eye corners
    coincide."""
    pts = np.asarray(landmarks, dtype=np.float64)
    if pts.shape != (68, 3) or not np.isfinite(pts).all():
        raise ValueError(f"expected 68 finite 3D landmarks, got shape {pts.shape}")
    inner = pts[INNER] - pts[INNER].mean(axis=0)
    _, s, vt = np.linalg.svd(inner, full_matrices=False)
    if s[1] < 1e-9 * max(s[0], 1e-300):
        raise ValueError("the inner landmarks do not span a plane")
    z = vt[2]
    if np.dot(pts[NOSE_TIP] - pts[INNER].mean(axis=0), z) < 0:
        z = -z  # forward: the nose tip's side
    x = pts[LEFT_EYE_OUTER] - pts[RIGHT_EYE_OUTER]
    x = x - np.dot(x, z) * z
    if np.linalg.norm(x) < 1e-12:
        raise ValueError("the outer eye corners coincide in the face plane")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def model_face_frame(v_template: np.ndarray, landmarks_of: object) -> np.ndarray:
    """:func:`face_frame` of a head model's mean shape: ``landmarks_of`` maps the
    template ``(N, 3)`` to its 68 landmarks ``(68, 3)``."""
    return face_frame(landmarks_of(np.asarray(v_template, np.float64)))  # type: ignore[operator]


def frame_adapter(ours: np.ndarray, theirs: np.ndarray) -> np.ndarray:
    """The rotation ``M`` that takes a pose in our model's axes to the same head's
    pose in another model's axes, both face frames given (:func:`face_frame`):
    a head that our model poses as ``R`` is posed by the other model as
    ``R ours^T theirs``, so ``M = ours^T theirs`` and both report the same
    face-frame pose."""
    return np.asarray(ours, np.float64).T @ np.asarray(theirs, np.float64)
