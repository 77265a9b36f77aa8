"""The readers of the benchmarks' mesh and landmark files, and their refusals."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from dad3dheads.errors import InputError
from dad3dheads.evaluations.landmarks import (
    NOW_LANDMARKS_68,
    read_landmark_array,
    read_lnd,
    read_pp,
)
from dad3dheads.evaluations.meshio import read_mesh
from tests.evaluations.fabricate import write_obj, write_ply_ascii, write_pp

V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1]], float)
F = np.array([[0, 1, 2], [0, 2, 3], [0, 1, 4]])


@pytest.mark.parametrize("style", ["plain", "textured", "negative"])
def test_obj_styles(tmp_path, style):
    write_obj(tmp_path / "m.obj", V, F, style)
    m = read_mesh(tmp_path / "m.obj")
    np.testing.assert_allclose(m.vertices, V)
    np.testing.assert_array_equal(m.faces, F)


def test_obj_polygons_are_fans(tmp_path):
    (tmp_path / "q.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1/1 2/2/2 3/3/3 4/4/4\n"
    )
    np.testing.assert_array_equal(read_mesh(tmp_path / "q.obj").faces, [[0, 1, 2], [0, 2, 3]])


def test_ply_ascii_and_binary(tmp_path):
    write_ply_ascii(tmp_path / "a.ply", V, F)
    m = read_mesh(tmp_path / "a.ply")
    np.testing.assert_allclose(m.vertices, V, atol=1e-6)
    np.testing.assert_array_equal(m.faces, F)
    for order, fmt in (("<", "binary_little_endian"), (">", "binary_big_endian")):
        header = (
            f"ply\nformat {fmt} 1.0\nelement vertex {len(V)}\nproperty float x\nproperty float y\n"
            f"property float z\nproperty uchar red\nelement face {len(F) + 1}\n"
            "property list uchar int vertex_indices\nend_header\n"
        ).encode()
        body = b"".join(struct.pack(order + "fffB", *p, 7) for p in V)
        body += b"".join(struct.pack(order + "Biii", 3, *f) for f in F)
        body += struct.pack(order + "Biiii", 4, 0, 1, 2, 3)  # a quad: the slow path
        (tmp_path / "b.ply").write_bytes(header + body)
        m = read_mesh(tmp_path / "b.ply")
        np.testing.assert_allclose(m.vertices, V, atol=1e-6)
        np.testing.assert_array_equal(m.faces, [*F.tolist(), [0, 1, 2], [0, 2, 3]])


def test_mesh_refusals_name_the_file(tmp_path):
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 9\n")
    with pytest.raises(InputError, match=r"bad\.obj: faces index vertices outside 1\.\.2"):
        read_mesh(tmp_path / "bad.obj")
    (tmp_path / "nan.obj").write_text("v 0 0 x\n")
    with pytest.raises(InputError, match=r"nan\.obj: a vertex coordinate is not a number"):
        read_mesh(tmp_path / "nan.obj")
    (tmp_path / "m.stl").write_text("")
    with pytest.raises(InputError, match=r"m\.stl: expected a mesh file \(\.obj or \.ply\)"):
        read_mesh(tmp_path / "m.stl")
    (tmp_path / "t.ply").write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 5\n"
        b"property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    with pytest.raises(InputError, match=r"t\.ply: the file ends before"):
        read_mesh(tmp_path / "t.ply")


def test_pp_lnd_npy_txt(tmp_path):
    pts = np.arange(21, dtype=float).reshape(7, 3) * 1.5
    write_pp(tmp_path / "s.pp", pts)
    np.testing.assert_allclose(read_pp(tmp_path / "s.pp"), pts, atol=1e-6)
    (tmp_path / "s.lnd").write_text(
        "".join(f"{i + 1} {x} {y} {z}\n" for i, (x, y, z) in enumerate(pts))
    )
    np.testing.assert_allclose(read_lnd(tmp_path / "s.lnd"), pts)
    np.save(tmp_path / "p.npy", pts)
    np.testing.assert_allclose(read_landmark_array(tmp_path / "p.npy"), pts)
    np.save(tmp_path / "p1.npy", pts[None])  # (1, 7, 3): the official 7-point files' shape
    np.testing.assert_allclose(read_landmark_array(tmp_path / "p1.npy"), pts)
    (tmp_path / "p.txt").write_text("\n".join(",".join(map(str, r)) for r in pts))
    np.testing.assert_allclose(read_landmark_array(tmp_path / "p.txt"), pts)
    assert NOW_LANDMARKS_68 == (36, 39, 42, 45, 33, 48, 54)


def test_landmark_refusals(tmp_path):
    write_pp(tmp_path / "six.pp", np.zeros((6, 3)))
    with pytest.raises(
        InputError, match=r"six\.pp: expected the 7 landmarks .* got shape \(6, 3\)"
    ):
        read_pp(tmp_path / "six.pp")
    (tmp_path / "bad.pp").write_text('<PickedPoints><point x="1" y="2"/></PickedPoints>')
    with pytest.raises(InputError, match=r"bad\.pp: a <point> element without numeric x, y and z"):
        read_pp(tmp_path / "bad.pp")
    (tmp_path / "s.lnd").write_text("1 a b c\n")
    with pytest.raises(InputError, match=r"s\.lnd:1: expected numbers"):
        read_lnd(tmp_path / "s.lnd")
    np.save(tmp_path / "p.npy", np.zeros((68, 3)))
    with pytest.raises(InputError, match=r"p\.npy: expected the 7 landmarks"):
        read_landmark_array(tmp_path / "p.npy")
    np.save(tmp_path / "p2.npy", np.zeros((2, 7, 3)))  # two batches: not one prediction
    with pytest.raises(InputError, match=r"p2\.npy: expected the 7 landmarks .* \(2, 7, 3\)"):
        read_landmark_array(tmp_path / "p2.npy")
