"""The face frame: the zero pose from a head's own 68 landmarks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dad3dheads.geometry.euler import euler_to_matrix, matrix_to_euler
from dad3dheads.headmodel import assets_from_model, load_head_model
from dad3dheads.headmodel.frame import face_frame, frame_adapter


def _open_landmarks() -> np.ndarray:
    d = load_head_model("open")
    a = assets_from_model(d)
    v = torch.as_tensor(np.asarray(d.v_template, np.float64))[None]
    return a.landmarks_68.apply(v, torch.as_tensor(np.asarray(a.faces, np.int64)))[0].numpy()


def _tilted_face(pitch_deg: float) -> np.ndarray:
    """68 points: a flat face (z = 0) with the nose tip forward, turned by ``pitch_deg``
    about x (top of the face backward for positive values)."""
    rng = np.random.default_rng(1)
    pts = np.zeros((68, 3))
    pts[:, :2] = rng.uniform(-1, 1, (68, 2))
    pts[36], pts[45] = (-0.8, 0.3, 0), (0.8, 0.3, 0)
    pts[30], pts[33] = (0, 0, 0.4), (0, 0, -0.4)  # off the plane, balanced: it stays z = 0
    t = np.radians(pitch_deg)
    Rx = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    return pts @ Rx.T, Rx


def test_the_frame_is_a_rotation_that_follows_the_landmarks():
    lm = _open_landmarks()
    A = face_frame(lm)
    np.testing.assert_allclose(A @ A.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(A) == pytest.approx(1.0)
    # turn the landmarks: the frame turns with them (and moving them changes nothing)
    Q = euler_to_matrix(torch.tensor([0.4, -0.2, 0.1], dtype=torch.float64), "dad3d").numpy()
    np.testing.assert_allclose(face_frame(lm @ Q.T + [1.0, 2.0, 3.0]), A @ Q.T, atol=1e-10)
    flat, Rx = _tilted_face(10.0)
    # the plane's normal, toward the nose; x along the eye corners
    np.testing.assert_allclose(face_frame(flat), Rx.T, atol=1e-9)


def test_the_open_model_face_looks_up_in_its_own_axes():
    """The open model's inner-landmark plane leans back (chin forward) by about 8 degrees in
    its axes, so its zero model rotation is reported as looking up."""
    A = face_frame(_open_landmarks())
    F = np.diag([1.0, -1.0, -1.0])  # the frontal head in the vision frame
    yaw, pitch, roll = np.degrees(matrix_to_euler(torch.as_tensor(F @ A.T), "dad3d").numpy())
    assert abs(yaw) < 0.1 and abs(roll) < 0.1
    assert -10.0 < pitch < -6.0  # negative: up (docs/conventions.md §7)
    # the same head posed by its own face frame reads zero
    zero = matrix_to_euler(torch.as_tensor(F @ A @ A.T), "dad3d").numpy()
    np.testing.assert_allclose(zero, 0.0, atol=1e-9)


def test_adapter_gives_both_models_the_same_face_pose():
    ours = face_frame(_open_landmarks())
    theirs, _ = _tilted_face(-12.0)
    B = face_frame(theirs)
    M = frame_adapter(ours, B)
    R = euler_to_matrix(torch.tensor([0.3, 0.1, -0.05], dtype=torch.float64), "dad3d").numpy()
    np.testing.assert_allclose((R @ M) @ B.T, R @ ours.T, atol=1e-12)


def test_degenerate_landmarks_are_refused():
    with pytest.raises(ValueError, match="68 finite"):
        face_frame(np.zeros((5, 3)))
    line = np.zeros((68, 3))
    line[:, 0] = np.arange(68)
    with pytest.raises(ValueError, match="plane"):
        face_frame(line)
