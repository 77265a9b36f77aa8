"""BIWI Kinect Head Pose (Fanelli et al., IJCV 2013): its files and its Euler convention.

**Native layout** (``kinect_head_pose_db/hpdb``; ROOT may be ``hpdb`` or a
folder above it)::

    <seq>/frame_<n>_rgb.png     the 640 x 480 colour frame
    <seq>/frame_<n>_pose.txt    3 rows of the 3x3 rotation M, a blank line, the head centre (mm)
    <seq>/rgb.cal               the colour camera: 3x3 intrinsics, distortion, the 3x3
                                rotation and translation from the depth camera (blocks
                                separated by blank lines), optionally the image size

``<seq>`` is ``01`` .. ``24``. The pose is given in the depth camera's frame;
the protocol scores ``M`` as it is (the colour camera's ~1 degree extrinsic
rotation is not applied), and so does this module.

**Pre-cropped form** (``BIWI_noTrack.npz`` of the FSA-Net / Hopenet line of
head-pose papers): ``image`` ``(N, S, S, 3)`` face crops written by OpenCV
(BGR), ``pose`` ``(N, 3)`` = ``[yaw, pitch, roll]`` in degrees, computed from
``M`` by the protocol's formulas below.

**The convention.** The protocol (Hopenet, FSA-Net) takes ``Mt = M^T`` and::

    pitch = atan2(Mt[2,1], Mt[2,2])
    yaw   = -atan2(-Mt[2,0], sqrt(Mt[2,1]^2 + Mt[2,2]^2))
    roll  = -atan2(Mt[1,0], Mt[0,0])

i.e. ``M^T = Rz(-roll) Ry(-yaw) Rx(pitch)`` (right-handed axis rotations).
BIWI's camera frame is the vision frame (x right, y down, z forward: its
calibration projects ``u = fx x / z + cx``, ``v = fy y / z + cy``), and ``M`` is
the identity for a head facing the camera; its head frame is therefore ours
(x to the subject's left, y up, z out of the face) turned by
``F = diag(1, -1, -1)``, and the product's vision-frame rotation ``R``
(``docs/conventions.md`` section 3) relates to it by::

    M = R F          R = M F

With that, the BIWI angles of a head equal its AFLW2000-3D ``Pose_Para``
angles (``geometry.euler`` ``"aflw2000"``), which is what the literature
relies on when it trains on 300W-LP and tests on BIWI with one set of angles
(the tests check this identity). ``geometry.matrix_to_euler(R, "biwi")`` is
the same convention.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry.projection import FLIP
from ..io import NPY_ERRORS, read_text

__all__ = [
    "BiwiCalibration",
    "BiwiDataset",
    "BiwiSample",
    "angles_to_biwi_matrix",
    "biwi_matrix_to_angles",
    "biwi_matrix_to_rotation",
    "read_biwi",
    "read_calibration",
    "read_pose_txt",
    "rotation_to_biwi_matrix",
]

_FRAME = re.compile(r"^frame_(\d+)_pose\.txt$")


def _axis(angle: np.ndarray, axis: int) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((*np.shape(angle), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i], R[..., j, j] = c, c
    R[..., i, j], R[..., j, i] = -s, s
    return R


def biwi_matrix_to_angles(M: np.ndarray) -> np.ndarray:
    """``(..., 3)`` degrees ``(pitch, yaw, roll)`` of BIWI matrices ``(..., 3, 3)`` (the
    protocol's formulas, module docstring)."""
    Mt = np.swapaxes(np.asarray(M, np.float64), -1, -2)
    pitch = np.arctan2(Mt[..., 2, 1], Mt[..., 2, 2])
    yaw = -np.arctan2(-Mt[..., 2, 0], np.hypot(Mt[..., 2, 1], Mt[..., 2, 2]))
    roll = -np.arctan2(Mt[..., 1, 0], Mt[..., 0, 0])
    return np.degrees(np.stack([pitch, yaw, roll], axis=-1))


def angles_to_biwi_matrix(pitch_yaw_roll_deg: np.ndarray) -> np.ndarray:
    """The BIWI matrix ``M`` of ``(..., 3)`` degrees ``(pitch, yaw, roll)``:
    ``M^T = Rz(-roll) Ry(-yaw) Rx(pitch)``."""
    a = np.radians(np.asarray(pitch_yaw_roll_deg, np.float64))
    pitch, yaw, roll = a[..., 0], a[..., 1], a[..., 2]
    Mt = _axis(-roll, 2) @ _axis(-yaw, 1) @ _axis(pitch, 0)
    return np.swapaxes(Mt, -1, -2)


def rotation_to_biwi_matrix(R: np.ndarray) -> np.ndarray:
    """BIWI's ``M = R F`` from the product's vision-frame rotation ``R``."""
    return np.asarray(R, np.float64) @ FLIP


def biwi_matrix_to_rotation(M: np.ndarray) -> np.ndarray:
    """The product's vision-frame rotation ``R = M F`` from BIWI's ``M``."""
    return np.asarray(M, np.float64) @ FLIP


@dataclass(frozen=True)
class BiwiCalibration:
    """A camera's ``rgb.cal``: intrinsics ``K`` (3x3), distortion, extrinsic ``R``, ``t``."""

    K: np.ndarray
    distortion: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray

    @property
    def focal(self) -> float:
        """The mean focal length in pixels."""
        return float((self.K[0, 0] + self.K[1, 1]) / 2.0)


@dataclass(frozen=True)
class BiwiSample:
    """One frame: its id, sequence, image (a path, or an index into the npz) and ``M``."""

    id: str
    sequence: str
    image: Path | int
    matrix: np.ndarray
    centre: np.ndarray | None = None


@dataclass
class BiwiDataset:
    """The samples of a BIWI copy, native or pre-cropped."""

    source: Path
    kind: str  # "native" or "npz"
    samples: list[BiwiSample]
    calibration: dict[str, BiwiCalibration]

    def npz_images(self) -> np.ndarray:
        """The npz's images as RGB ``(N, S, S, 3)`` uint8 (the file holds OpenCV's BGR)."""
        if self.kind != "npz":
            raise InputError(f"{self.source}: not a pre-cropped .npz")
        with np.load(self.source, allow_pickle=False) as z:
            return np.ascontiguousarray(np.asarray(z["image"])[..., ::-1]).astype(np.uint8)


def _blocks(path: Path) -> list[list[list[float]]]:
    """Blocks of numeric rows separated by blank lines."""
    lines = read_text(path, "a BIWI text file of numbers").splitlines()
    blocks: list[list[list[float]]] = [[]]
    for n, line in enumerate(lines, 1):
        parts = line.split()
        if not parts:
            if blocks[-1]:
                blocks.append([])
            continue
        try:
            blocks[-1].append([float(v) for v in parts])
        except ValueError:
            raise InputError(f"{path}:{n}: expected numbers, got {line.strip()!r}") from None
    return [b for b in blocks if b]


def read_pose_txt(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(M, centre)`` of a ``frame_<n>_pose.txt``: 3 rows of 3 numbers, then the centre."""
    p = Path(path)
    rows = [r for b in _blocks(p) for r in b]
    if len(rows) != 4 or any(len(r) != 3 for r in rows):
        raise InputError(
            f"{p}: expected a BIWI pose file: 3 rows of the 3x3 rotation, then the head "
            f"centre (3 numbers), got {len(rows)} rows"
        )
    M = np.asarray(rows[:3], np.float64)
    if not np.allclose(M @ M.T, np.eye(3), atol=1e-3) or np.linalg.det(M) < 0:
        raise InputError(f"{p}: the 3x3 matrix is not a rotation (M M^T != I or det < 0)")
    return M, np.asarray(rows[3], np.float64)


def read_calibration(path: str | Path) -> BiwiCalibration:
    """A BIWI ``rgb.cal`` / ``depth.cal`` (module docstring)."""
    p = Path(path)
    b = _blocks(p)
    ok = len(b) >= 4 and len(b[0]) == 3 and all(len(r) == 3 for r in b[0])
    ok = ok and len(b[2]) == 3 and all(len(r) == 3 for r in b[2]) and len(b[3][0]) == 3
    if not ok:
        raise InputError(
            f"{p}: expected a BIWI calibration file: the 3x3 intrinsics, the distortion, "
            "the 3x3 rotation and the translation, in blocks separated by blank lines"
        )
    return BiwiCalibration(
        np.asarray(b[0], np.float64),
        np.asarray(b[1][0], np.float64),
        np.asarray(b[2], np.float64),
        np.asarray(b[3][0], np.float64),
    )


def _native_root(root: Path) -> Path | None:
    for cand in (root, root / "hpdb", root / "kinect_head_pose_db" / "hpdb"):
        if cand.is_dir() and any(cand.glob("*/frame_*_pose.txt")):
            return cand
    return None


def read_biwi(root: str | Path) -> BiwiDataset:
    """A BIWI copy: the native folders (ROOT, ROOT/hpdb or ROOT/kinect_head_pose_db/hpdb)
    or a pre-cropped ``.npz`` file."""
    p = Path(root)
    if p.is_file() and p.suffix.lower() == ".npz":
        return _read_npz(p)
    if not p.exists():
        raise InputError(f"{p}: no such BIWI folder or .npz file")
    base = _native_root(p) if p.is_dir() else None
    if base is None:
        raise InputError(
            f"{p}: not a BIWI copy (expected <seq>/frame_<n>_pose.txt with "
            "frame_<n>_rgb.png, here or in hpdb/, or a pre-cropped .npz file)"
        )
    samples, calibration = [], {}
    for seq_dir in sorted(d for d in base.iterdir() if d.is_dir()):
        seq = seq_dir.name
        if (seq_dir / "rgb.cal").is_file():
            calibration[seq] = read_calibration(seq_dir / "rgb.cal")
        for pose in sorted(seq_dir.glob("frame_*_pose.txt")):
            m = _FRAME.match(pose.name)
            if not m:
                continue
            M, centre = read_pose_txt(pose)
            image = seq_dir / f"frame_{m.group(1)}_rgb.png"
            samples.append(BiwiSample(f"{seq}/frame_{m.group(1)}", seq, image, M, centre))
    return BiwiDataset(base, "native", samples, calibration)


def _read_npz(path: Path) -> BiwiDataset:
    try:
        with np.load(path, allow_pickle=False) as z:
            if "pose" not in z.files or "image" not in z.files:
                raise InputError(
                    f"{path}: expected the arrays 'image' (N, S, S, 3) and 'pose' (N, 3: "
                    f"yaw, pitch, roll in degrees), found {', '.join(z.files) or 'none'}"
                )
            pose = np.asarray(z["pose"], np.float64)
            n_images = int(z["image"].shape[0])
    except NPY_ERRORS as exc:
        raise InputError(f"{path}: not a readable .npz file ({exc})") from None
    if pose.ndim != 2 or pose.shape[1] != 3 or pose.shape[0] != n_images:
        raise InputError(
            f"{path}: 'pose' must be (N, 3) with one row per image, got {pose.shape} for "
            f"{n_images} images"
        )
    yaw, pitch, roll = pose[:, 0], pose[:, 1], pose[:, 2]
    M = angles_to_biwi_matrix(np.stack([pitch, yaw, roll], axis=1))
    samples = [BiwiSample(f"npz/{i:05d}", "all", i, M[i]) for i in range(pose.shape[0])]
    return BiwiDataset(path, "npz", samples, {})
