"""Temporal smoothing of a tracked head: the One Euro filter, on points and on rotations.

The One Euro filter (Casiez, Roussel and Vogel, "1€ Filter: A Simple
Speed-based Low-pass Filter for Noisy Input in Interactive Systems", CHI 2012)
is an exponential low-pass whose cutoff frequency rises with the signal's
speed: a still head is smoothed hard (its jitter goes), a moving one lightly
(it does not lag). Per frame, with ``dt`` the time since the previous frame in
seconds:

* ``alpha(fc) = 1 / (1 + 1 / (2 pi fc dt))``: the low-pass weight of cutoff
  ``fc`` (Hz);
* the speed ``dx = (x - x_hat_prev) / dt`` is itself low-passed at
  ``d_cutoff`` (Hz) to ``dx_hat``;
* the cutoff is ``fc = min_cutoff + beta * |dx_hat|``;
* ``x_hat = x_hat_prev + alpha(fc) (x - x_hat_prev)``.

Here the filter runs on two kinds of signal (:class:`SmoothingParams`):

* **points**: the 68 landmarks drive the cutoff, with ``|dx_hat|`` the mean
  over the 68 points of their speed divided by the head's size (the longer
  side of its head box, pixels), so ``beta`` is in seconds per head size and
  the same settings fit a face 100 or 1,000 pixels tall. Every other position
  of the head moves with that cutoff (the same ``alpha``): the 191 / 445
  landmarks, the mesh (image pixels and the OBJ's model units), and the
  weak-perspective translation and scale, so the landmarks, the mesh and the
  overlay stay one rigid picture.
* **rotation**: on the rotation manifold, not on Euler angles (which wrap at
  +-180 degrees and couple near +-90 degrees of pitch). The rotation is a unit
  quaternion kept in the hemisphere of the previous estimate (``q`` and ``-q``
  are the same rotation); the speed is the angle from the previous estimate to
  the new rotation divided by ``dt`` (rad/s), low-passed as a vector (the
  axis-angle of the step); the estimate moves toward the new rotation along
  the great circle by ``alpha`` (spherical linear interpolation). The Euler
  angles are derived from the smoothed matrix.

The time step comes from the frames' own time stamps, so a variable frame
rate and a track that was out of view for a while (``dt`` large, ``alpha``
near 1: it starts afresh) need nothing special.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from ..inference.predictor import HeadPrediction

__all__ = [
    "DEFAULT_SMOOTHING",
    "HeadSmoother",
    "OneEuroFilter",
    "OneEuroParams",
    "PoseContinuity",
    "RotationFilter",
    "SmoothingParams",
    "face_euler_deg",
    "low_pass_alpha",
]

#: the shortest time step used (seconds): two frames with one time stamp are 1 ms apart
MIN_DT = 1e-3


def low_pass_alpha(cutoff: float, dt: float) -> float:
    """The weight of the new sample in an exponential low-pass of cutoff ``cutoff`` Hz
    sampled every ``dt`` seconds: ``1 / (1 + tau / dt)`` with ``tau = 1 / (2 pi cutoff)``."""
    tau = 1.0 / (2.0 * math.pi * cutoff)
    return 1.0 / (1.0 + tau / dt)


@dataclass(frozen=True)
class OneEuroParams:
    """One Euro filter settings.

    Attributes:
        min_cutoff: the cutoff of a still signal, Hz (lower: smoother, more lag when
            slow).
        beta: how fast the cutoff rises with speed, Hz per unit of speed: for points
            Hz per (head size / s), i.e. per head size; for the rotation Hz per
            (rad / s), i.e. per radian. Higher: less lag when moving, more jitter.
        d_cutoff: the cutoff of the speed estimate itself, Hz.
    """

    min_cutoff: float
    beta: float
    d_cutoff: float = 1.0

    def __post_init__(self) -> None:
        for name in ("min_cutoff", "d_cutoff"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"One Euro {name} must be a positive number of Hz, got {value}")
        if not (math.isfinite(self.beta) and self.beta >= 0):
            raise InputError(f"One Euro beta must be a number >= 0, got {self.beta}")


@dataclass(frozen=True)
class SmoothingParams:
    """The settings of :class:`HeadSmoother` (module docstring): ``points`` for the
    landmarks, mesh, translation and scale (speed in head sizes per second),
    ``rotation`` for the head rotation (speed in rad/s).

    The defaults were chosen on the synthetic turning-head clip of
    ``tests/video`` (a fast turn at 30 frames/s), trading the frame-to-frame
    jitter (standard deviation of the second difference) of the landmarks and the
    yaw against a lag of about a frame behind the unsmoothed signal at that speed,
    less when slower; a larger ``beta`` lags less and smooths less
    (``docs/inference.md``, Video, has the measured figures).
    """

    points: OneEuroParams = field(
        default_factory=lambda: OneEuroParams(min_cutoff=1.0, beta=3.0, d_cutoff=2.0)
    )
    rotation: OneEuroParams = field(
        default_factory=lambda: OneEuroParams(min_cutoff=1.0, beta=0.6, d_cutoff=2.0)
    )

    def to_json(self) -> dict[str, dict[str, float]]:
        """The settings as written into the run's record."""
        return {
            k: {"min_cutoff": p.min_cutoff, "beta": p.beta, "d_cutoff": p.d_cutoff}
            for k, p in (("points", self.points), ("rotation", self.rotation))
        }


#: ``dad3d predict clip.mp4``'s smoothing (``--smooth one-euro``): docs/inference.md
DEFAULT_SMOOTHING = SmoothingParams()


class OneEuroFilter:
    """The One Euro filter of an ``(N, D)`` point set with one cutoff for the whole set.

    ``filter(t, x, unit)`` returns the smoothed set; :attr:`alpha` is then the weight
    it used, for the values that move with the set (:meth:`follow`).
    """

    def __init__(self, params: OneEuroParams) -> None:
        self.params = params
        self.alpha = 1.0
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t = 0.0

    def filter(self, t: float, x: np.ndarray, unit: float = 1.0) -> np.ndarray:
        """The set ``x`` at time ``t`` (seconds) smoothed; speeds are divided by ``unit``."""
        x = np.asarray(x, np.float64)
        if self._x is None or self._x.shape != x.shape:
            self._x, self._dx, self._t, self.alpha = x.copy(), np.zeros_like(x), t, 1.0
            return x.copy()
        assert self._dx is not None
        dt = max(t - self._t, MIN_DT)
        p = self.params
        dx = (x - self._x) / dt
        self._dx = self._dx + low_pass_alpha(p.d_cutoff, dt) * (dx - self._dx)
        speed = float(np.linalg.norm(self._dx, axis=-1).mean()) / max(unit, 1e-9)
        self.alpha = low_pass_alpha(p.min_cutoff + p.beta * speed, dt)
        self._x = self._x + self.alpha * (x - self._x)
        self._t = t
        return self._x.copy()


class _Follower:
    """An exponential low-pass run with another filter's weight (:attr:`OneEuroFilter.alpha`)."""

    def __init__(self) -> None:
        self._x: np.ndarray | None = None

    def follow(self, x: np.ndarray, alpha: float) -> np.ndarray:
        x = np.asarray(x, np.float64)
        if self._x is None or self._x.shape != x.shape:
            self._x = x.copy()
        else:
            self._x = self._x + alpha * (x - self._x)
        return self._x.copy()


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """``(w, x, y, z)`` unit quaternion of a rotation matrix (Shepperd's method: the
    largest of the four squared components first, stable near 180 degrees)."""
    R = np.asarray(R, np.float64)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    diag = (tr, R[0, 0], R[1, 1], R[2, 2])
    k = int(np.argmax(diag))
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + tr, 1e-300))
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 1e-300))
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 + R[1, 1] - R[0, 0] - R[2, 2], 1e-300))
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 + R[2, 2] - R[0, 0] - R[1, 1], 1e-300))
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    out = np.asarray(q, np.float64)
    return out / np.linalg.norm(out)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a ``(w, x, y, z)`` quaternion (normalised first)."""
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _step_axis_angle(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """The axis-angle vector (radians) of the rotation from ``q0`` to ``q1`` in ``q0``'s
    frame (``q0^-1 q1``), both unit and in one hemisphere."""
    conj = q0 * np.array([1.0, -1.0, -1.0, -1.0])
    d = _quaternion_multiply(conj, q1)
    if d[0] < 0:
        d = -d
    s = float(np.linalg.norm(d[1:]))
    if s < 1e-12:
        return 2.0 * d[1:]  # small-angle limit
    angle = 2.0 * math.atan2(s, float(d[0]))
    return d[1:] / s * angle


def slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """The unit quaternion a fraction ``t`` of the way from ``q0`` to ``q1`` along the
    shorter great circle (``q1`` is taken in ``q0``'s hemisphere)."""
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly the same: the chord is the arc
        q = q0 + t * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(min(1.0, dot))
    s = math.sin(theta)
    return (math.sin((1 - t) * theta) * q0 + math.sin(t * theta) * q1) / s


class RotationFilter:
    """The One Euro filter of a rotation matrix on the rotation manifold (module docstring).

    ``filter(t, R)`` returns the smoothed ``(3, 3)`` rotation; :attr:`quaternion` is
    the estimate, kept in the hemisphere of the previous one.
    """

    def __init__(self, params: OneEuroParams) -> None:
        self.params = params
        self.quaternion: np.ndarray | None = None
        self._w = np.zeros(3)
        self._t = 0.0

    def filter(self, t: float, R: np.ndarray) -> np.ndarray:
        """The rotation ``R`` at time ``t`` (seconds) smoothed."""
        q = matrix_to_quaternion(R)
        if self.quaternion is None:
            self.quaternion, self._w, self._t = q, np.zeros(3), t
            return quaternion_to_matrix(q)
        if float(np.dot(q, self.quaternion)) < 0:
            q = -q  # the same rotation, in the estimate's hemisphere
        dt = max(t - self._t, MIN_DT)
        p = self.params
        w = _step_axis_angle(self.quaternion, q) / dt  # rad/s
        self._w = self._w + low_pass_alpha(p.d_cutoff, dt) * (w - self._w)
        alpha = low_pass_alpha(p.min_cutoff + p.beta * float(np.linalg.norm(self._w)), dt)
        self.quaternion = slerp(self.quaternion, q, alpha)
        self._t = t
        return quaternion_to_matrix(self.quaternion)


def face_euler_deg(R: np.ndarray, face_frame: np.ndarray) -> dict[str, float]:
    """``{"yaw", "pitch", "roll"}`` (degrees, ``dad3d`` convention) of the face-frame pose
    ``R @ face_frame.T``, as :class:`~dad3dheads.inference.HeadPrediction` reports them."""
    import torch

    from ..geometry.euler import matrix_to_euler
    from ..inference.predictor import EULER_CONVENTION

    A = np.asarray(face_frame, np.float64)
    pose = torch.from_numpy(np.asarray(R, np.float64) @ A.T)
    euler = np.degrees(matrix_to_euler(pose, EULER_CONVENTION).numpy())
    return dict(zip(("yaw", "pitch", "roll"), map(float, euler), strict=True))


class HeadSmoother:
    """One track's smoothing: every frame's :class:`~dad3dheads.inference.HeadPrediction`
    in, the smoothed one out (module docstring: what moves with what).

    The head's ``params`` (shape, expression, jaw, 6D rotation as the network gave
    them), boxes, score and crop are the frame's own.
    """

    def __init__(self, params: SmoothingParams = DEFAULT_SMOOTHING) -> None:
        self.params = params
        self._points = OneEuroFilter(params.points)
        self._followers: dict[str, _Follower] = {}
        self._rotation = RotationFilter(params.rotation)
        self._rotation_view = RotationFilter(params.rotation)

    def _follow(self, key: str, x: np.ndarray, alpha: float) -> np.ndarray:
        if key not in self._followers:
            self._followers[key] = _Follower()
        return self._followers[key].follow(x, alpha)

    def __call__(self, t: float, head: HeadPrediction) -> HeadPrediction:
        """``head`` (this frame's, at ``t`` seconds) smoothed with this track's past."""
        unit = float(max(head.head_box[2], head.head_box[3]))
        lm68 = self._points.filter(t, head.landmarks_68, unit)
        a = self._points.alpha

        def opt(key: str, x: np.ndarray | None) -> np.ndarray | None:
            return None if x is None else self._follow(key, x, a)

        camera = self._follow("camera", np.array([*head.translation, head.scale], np.float64), a)
        R = self._rotation.filter(t, head.rotation_matrix)
        R_view = self._rotation_view.filter(t, head.rotation_view)
        return replace(
            head,
            landmarks_68=lm68,
            landmarks_191=opt("191", head.landmarks_191),
            landmarks_445=opt("445", head.landmarks_445),
            vertices=self._follow("vertices", head.vertices, a),
            mesh_vertices=self._follow("mesh", head.mesh_vertices, a),
            rotation_matrix=R,
            rotation_view=R_view,
            euler_deg=face_euler_deg(R, head.face_frame),
            translation=[float(v) for v in camera[:-1]],
            scale=float(camera[-1]),
        )


#: the fastest head turn taken as real, degrees per second: voluntary head turns peak at
#: a few hundred degrees per second; a step faster than this plus ``JUMP_MARGIN_DEG`` is
#: a fault of the frame's prediction, not motion
MAX_TURN_DEG_PER_S = 600.0
#: degrees a single frame's rotation may differ from the last accepted one beyond the
#: turn speed (the network's own frame-to-frame spread near profile)
JUMP_MARGIN_DEG = 30.0
#: the mirror of a rotation in the vision frame (x right): yaw and roll change sign
_MIRROR = np.diag([-1.0, 1.0, 1.0])


def rotation_angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    """The angle of the rotation taking ``A`` to ``B``, degrees."""
    c = (float(np.trace(np.asarray(A).T @ np.asarray(B))) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


class PoseContinuity:
    """One track's check that its head rotation moves as a head can.

    A frame whose rotation differs from the last accepted one by more than
    ``MAX_TURN_DEG_PER_S * dt + JUMP_MARGIN_DEG`` is a fault (a profile read as the
    other profile, a 180 degree flip of yaw), repaired, not smoothed:

    * ``"mirror"``: its mirror-ambiguous solution ``F R F`` (``F = diag(-1, 1, 1)``:
      yaw and roll negated, what a network confusing the two sides of a face gives)
      is within the bound: that one is used;
    * ``"held"``: else the last accepted rotation is kept.

    A mirror repair that stays continuous goes on as long as the network keeps reading
    the wrong side (a whole profile); after ``max_held`` frames held in a row the
    frame's own rotation is accepted again (the head did turn, while the track was not
    confirmed). :meth:`check` returns the rotation to use and the repair made (``None``:
    none).
    """

    def __init__(self, max_held: int = 8) -> None:
        self.max_held = max_held
        self._last: tuple[float, np.ndarray] | None = None
        self._held = 0

    def check(self, t: float, R: np.ndarray) -> tuple[np.ndarray, str | None]:
        R = np.asarray(R, np.float64)
        if self._last is None:
            self._last = (t, R)
            return R, None
        t0, R0 = self._last
        bound = MAX_TURN_DEG_PER_S * max(t - t0, MIN_DT) + JUMP_MARGIN_DEG
        if rotation_angle_deg(R0, R) <= bound or self._held >= self.max_held:
            self._last, self._held = (t, R), 0
            return R, None
        mirrored = _MIRROR @ R @ _MIRROR
        if rotation_angle_deg(R0, mirrored) <= bound:
            self._last, self._held = (t, mirrored), 0
            return mirrored, "mirror"
        self._held += 1
        return R0, "held"
