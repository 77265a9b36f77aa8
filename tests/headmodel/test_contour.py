"""The jaw line on the visible silhouette, from the posed mesh."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dad3dheads.geometry.euler import euler_to_matrix
from dad3dheads.headmodel import assets_from_model, load_head_model
from dad3dheads.headmodel.contour import JawContour


@pytest.fixture(scope="module")
def head():
    d = load_head_model("open")
    a = assets_from_model(d)
    v = np.asarray(d.v_template, np.float64)
    lm = a.landmarks_68.apply(torch.as_tensor(v)[None], torch.as_tensor(np.asarray(a.faces)))[0]
    return v, lm.numpy(), JawContour.for_model(v, a)


def _posed(v, lm, yaw_deg):
    R = euler_to_matrix(torch.tensor(np.radians([yaw_deg, 0.0, 0.0])), "dad3d").numpy()
    px = 1000.0  # orthographic, 1 mm = 1 px
    return (v @ R.T)[:, :2] * px, (lm @ R.T)[:17, :2] * px, R


def test_turned_away_side_moves_out_to_the_silhouette(head):
    v, lm, contour = head
    pts, jaw, R = _posed(v, lm, 60.0)  # positive yaw: the model's +x side turns away
    out = contour.march(pts, R, jaw)
    assert out.shape == (17, 2)
    moved = np.linalg.norm(out - jaw, axis=1)
    assert moved[8] == 0.0  # the chin stays
    assert np.all(moved[:8] < 3.0)  # the side toward the camera keeps its points
    assert np.all(moved[10:] > 10.0)  # the far side goes out to the outline (mm)
    outward = R[:2, 0] / np.linalg.norm(R[:2, 0])
    assert np.all((out[10:] - jaw[10:]) @ outward > 0)
    # nothing of a strip lies farther out than the point chosen for it
    for j in range(10, 17):
        assert np.all(pts[contour.strips[j]] @ outward <= out[j] @ outward + 1e-9)


def test_frontal_and_mirrored_heads_are_symmetric(head):
    v, lm, contour = head
    pts, jaw, R = _posed(v, lm, 0.0)
    out = contour.march(pts, R, jaw)
    np.testing.assert_allclose(out, jaw)  # frontal: the model's own points
    p3, j3, R3 = _posed(v, lm, 15.0)  # between 5 and 25 degrees: part way out
    part = np.linalg.norm(contour.march(p3, R3, j3) - j3, axis=1)
    full = contour.march(p3, R3, j3 * 0 + j3)  # the same call twice: deterministic
    np.testing.assert_allclose(part, np.linalg.norm(full - j3, axis=1))
    assert part[10:].max() > 0 and np.all(part[:8] == 0)
    p1, j1, R1 = _posed(v, lm, 50.0)
    p2, j2, R2 = _posed(v, lm, -50.0)
    a, b = contour.march(p1, R1, j1), contour.march(p2, R2, j2)
    # the mirror pose moves the other side by the same amounts
    np.testing.assert_allclose(
        np.linalg.norm(a - j1, axis=1)[::-1], np.linalg.norm(b - j2, axis=1), atol=0.5
    )
