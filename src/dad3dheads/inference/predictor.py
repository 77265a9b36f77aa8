"""Heads in an image: detect, crop, run DAD-3DNet, map everything back to the image.

>>> from dad3dheads.inference import Predictor
>>> predictor = Predictor.load()            # the shipped default model
>>> result = predictor.predict(image)       # (H, W, 3) uint8 RGB
>>> result.heads[0].landmarks_68            # (68, 2) image pixels

Detection runs on a reduced copy of an image above ``detect_max_pixels`` pixels
(512 x 512 by default; :func:`~dad3dheads.inference.detector.detect_reduced`), its
boxes scaled back;
each head is then cropped from the image at full resolution, reading only the
part its crop covers. Every coordinate is in the given image's pixels.

The crop is the dataset's evaluation preprocessing
(:class:`~dad3dheads.data.torch_dataset.DAD3DHeadsDataset` with
``train=False``): the head box extended by 10 % per side, clamped to the
image, longest side resized to the model's input size, centre-padded. Every
output is mapped back through that exact crop transform.

The default (:data:`DEFAULT_SETTINGS`): the mirror flip (two views per face, run as one
batch), the network as its exported ONNX graph in onnxruntime (``backend="onnx"``,
:mod:`dad3dheads.inference.onnx_backend`; the torch network's outputs within float32
rounding, every test-time view included), one intra-op thread for torch, onnxruntime and
the detector, and detection on a copy of at most
:data:`~dad3dheads.inference.detector.DEFAULT_DETECT_SIZE` squared pixels (512 x 512:
RetinaFace's anchor range, faces from 1/32 of the photo's side). ``backend="torch"`` runs
the torch network instead (the checkpoint is exported once into a cache otherwise).
:data:`FAST_SETTINGS` is the fast path: one view, the ONNX backend, detection on a
copy of at most :data:`FAST_DETECT_SIZE` squared pixels (``docs/inference.md`` has
their speed and accuracy).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from ..data.torch_dataset import EVAL_EXTENSION, crop_image, normalize_images
from ..defaults import DEFAULT_SHIFT, JAW_LINES, LANDMARK_SOURCES
from ..errors import InputError
from ..geometry.crop import CropBatch, CropTransform, extend_bbox, head_crop_transform
from ..geometry.euler import matrix_to_euler
from ..geometry.projection import GRAPHICS_TO_VISION
from ..headmodel.contour import JawContour
from ..headmodel.posing import pose_vertices
from ..model.regressor import HeadRegressor
from .detector import (
    DEFAULT_DETECT_SIZE,
    Detection,
    RetinaFaceDetector,
    detect_reduced,
    face_to_head_box,
)
from .onnx_backend import BACKENDS, OnnxNetwork
from .tta import check_zooms, diagonal_shifts, infer

__all__ = [
    "DEFAULT_SETTINGS",
    "FAST_DETECT_SIZE",
    "FAST_SETTINGS",
    "HeadPrediction",
    "ImagePrediction",
    "Predictor",
]

EULER_CONVENTION = "dad3d"
#: ``Predictor()``'s / ``dad3d predict``'s settings (the values of its defaults): the
#: mirror flip, the ONNX backend, one thread per library, detection at 512 px. One thread
#: because this network is small: on a 2-core machine a second thread gained nothing when
#: the machine was quiet and, when another process held a core, the two threads waited on
#: each other (``docs/results.md``, "Speed")
DEFAULT_SETTINGS: dict[str, Any] = {
    "flip": True,
    "shift": DEFAULT_SHIFT,
    "backend": "onnx",
    "onnx_threads": 1,
    "torch_threads": 1,
    "detect_max_pixels": DEFAULT_DETECT_SIZE * DEFAULT_DETECT_SIZE,
}
#: the fast path's detection size: a photo of more than this squared pixels is detected
#: on a copy reduced by a whole factor (a 512 x 600 photo on 170 x 200, a 640 x 480
#: frame on 213 x 160); faces under about 16 px in that copy are missed
FAST_DETECT_SIZE = 256
#: ``Predictor(**FAST_SETTINGS)`` / ``dad3d predict --fast``: one network pass per face
#: (no mirror, no shifts), the ONNX backend, detection on a reduced copy
FAST_SETTINGS: dict[str, Any] = {
    "flip": False,
    "shift": 0.0,
    "backend": "onnx",
    "detect_max_pixels": FAST_DETECT_SIZE * FAST_DETECT_SIZE,
}


@dataclass
class HeadPrediction:
    """One head, everything in original-image pixels unless said otherwise.

    Attributes:
        bbox: the face box ``[x, y, w, h]`` (the detector's, or the given one).
        score: the detector's confidence (1.0 for a given box).
        head_box: the head box the crop was made from.
        landmarks_68, landmarks_191, landmarks_445: ``(N, 2)`` (``None`` when
            the head model has no such set). The 68 are the mean of the
            mesh's and the landmark head's (``Predictor(landmarks=...)``), with
            the jaw line (0-16) on the face's visible silhouette by default
            (``Predictor(jaw="contour")``, :mod:`dad3dheads.headmodel.contour`);
            the others come from the mesh.
        landmarks_68_3d: ``(68, 2)`` the same 68 with the jaw line on the head
            model's fixed skin points (3D-consistent, as the DAD-3DHeads
            benchmark defines them), hidden or not.
        vertices: ``(V, 3)`` posed mesh, x / y in image pixels, z the depth
            in pixel units (larger is farther), the benchmark's frame.
        mesh_vertices: ``(V, 3)`` the posed mesh in head-model units in the
            graphics frame (x right, y up, z toward the viewer): what the OBJ holds.
        rotation_matrix: ``(3, 3)`` vision-frame head rotation relative to
            the camera (the benchmark submission's ``rotation_matrix``); for a
            view-frame model corrected for the viewing ray
            (:mod:`dad3dheads.geometry.view`).
        rotation_view: ``(3, 3)`` the head rotation relative to the ray from the
            camera through the head (what the crop shows, and what a
            weak-perspective fit to the image such as AFLW2000-3D's gives); the
            same as ``rotation_matrix`` for a camera-frame model.
        focal_length: the focal length in image pixels used for that
            correction (the given one, or the network's estimate; ``None``
            for a camera-frame model).
        euler_deg: ``{"yaw", "pitch", "roll"}`` in the ``dad3d`` convention, of the
            face-frame pose ``rotation_matrix @ face_frame.T`` (0, 0, 0: the face's
            inner-landmark plane parallel to the image, eyes level).
        face_frame: ``(3, 3)`` the head model's face frame
            (:mod:`dad3dheads.headmodel.frame`); :meth:`pose_rotation` applies it.
        translation, scale: the weak-perspective camera in crop units (as the
            network outputs them); ``crop`` maps crop pixels to the image.
        params: the unpacked head-model parameters.
    """

    bbox: tuple[float, float, float, float]
    score: float
    head_box: tuple[float, float, float, float]
    landmarks_68: np.ndarray
    landmarks_191: np.ndarray | None
    landmarks_445: np.ndarray | None
    vertices: np.ndarray
    mesh_vertices: np.ndarray
    rotation_matrix: np.ndarray
    rotation_view: np.ndarray
    focal_length: float | None
    euler_deg: dict[str, float]
    translation: list[float]
    scale: float
    crop: CropTransform
    params: dict[str, list[float]] = field(default_factory=dict)
    face_frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    landmarks_68_3d: np.ndarray | None = None

    def pose_rotation(self, view: bool = False) -> np.ndarray:
        """The face-frame head pose ``(3, 3)``: ``rotation_matrix`` (or, with ``view``,
        ``rotation_view``) times the transposed face frame; what ``euler_deg`` and the
        pose benchmarks read."""
        R = self.rotation_view if view else self.rotation_matrix
        return np.asarray(R, np.float64) @ np.asarray(self.face_frame, np.float64).T

    def to_json(self) -> dict[str, Any]:
        def pts(a: np.ndarray | None) -> list[list[float]] | None:
            return None if a is None else np.round(a, 3).tolist()

        out: dict[str, Any] = {
            "bbox": [round(float(v), 2) for v in self.bbox],
            "score": round(float(self.score), 5),
            "head_box": [round(float(v), 2) for v in self.head_box],
            "landmarks_68": pts(self.landmarks_68),
            "landmarks_68_3d": pts(self.landmarks_68_3d),
            "landmarks_191": pts(self.landmarks_191),
        }
        if self.landmarks_445 is not None:
            out["landmarks_445"] = pts(self.landmarks_445)
        out.update(
            rotation_matrix=np.round(self.rotation_matrix, 7).tolist(),
            rotation_matrix_view=np.round(self.rotation_view, 7).tolist(),
            rotation_matrix_face=np.round(self.pose_rotation(), 7).tolist(),
            euler_deg={k: round(v, 3) for k, v in self.euler_deg.items()},
            euler_convention=EULER_CONVENTION,
            focal_length=None if self.focal_length is None else round(self.focal_length, 2),
            translation=[round(v, 6) for v in self.translation],
            scale=round(self.scale, 6),
            crop={
                "origin": list(self.crop.origin),
                "scale": self.crop.scale,
                "pad": list(self.crop.pad),
            },
            params={k: [round(x, 6) for x in v] for k, v in self.params.items()},
        )
        return out


@dataclass
class ImagePrediction:
    """All heads of one image (``heads`` may be empty: no face found)."""

    image: str
    size: tuple[int, int]  # (W, H)
    heads: list[HeadPrediction]

    def to_json(self) -> dict[str, Any]:
        return {
            "image": self.image,
            "size": list(self.size),
            "heads": [h.to_json() for h in self.heads],
        }


class _Job(NamedTuple):
    """One head to run: its image, detection, head box and crop transform."""

    image_index: int
    detection: Detection
    head_box: tuple[float, float, float, float]
    transform: CropTransform


class Predictor:
    """A trained DAD-3DNet plus a face detector.

    Args:
        model: a :class:`~dad3dheads.model.regressor.HeadRegressor` (from a checkpoint:
            :func:`~dad3dheads.model.checkpoint.load_model`).
        detector: a callable ``image -> list[Detection]`` (RetinaFace by default,
            created on first use).
        detect_max_pixels: an image with more pixels is given to the detector
            reduced by an integer factor, its detections scaled back
            (:func:`~dad3dheads.inference.detector.detect_reduced`); default 512 x 512
            (:data:`~dad3dheads.inference.detector.DEFAULT_DETECT_SIZE`): a face under
            16 px in that copy, under 1/32 to 1/16 of the photo's side, is missed
            (``2048 * 2048``, the default until issue 37, finds them down to 1/128).
        batch_size: crops per network call.
        focal_length: the camera's focal length in image pixels when known
            (view-frame models estimate it otherwise); the principal point is
            taken at the image centre.
        flip: average each crop's prediction with its mirror image's
            (test-time augmentation, twice the network time; default on).
        landmarks: the 68 landmarks' source, ``fused`` (default), ``mesh`` or
            ``head`` (:func:`~dad3dheads.inference.tta.infer`).
        jaw: the jaw line of ``landmarks_68``: ``contour`` (default), on the
            visible silhouette as 2D landmark sets draw it, or ``3d``, the head
            model's fixed points (``landmarks_68_3d`` has them either way).
        zooms: test-time zooms of each crop about its centre, averaged with
            the flip (default ``(1.0,)``: one scale; ``(0.9, 1.0, 1.1)``
            triples the network time).
        shift: test-time shifts, crop pixels: each crop is also run shifted by
            ``(+-shift, +-shift)`` and the five views averaged (default
            :data:`~dad3dheads.defaults.DEFAULT_SHIFT`; 0: one view, a
            fifth of the network time).
        backend: ``"onnx"`` (default): the network's exported graph in onnxruntime, all
            of a batch's test-time views as one batch
            (:class:`~dad3dheads.inference.onnx_backend.OnnxNetwork`); or ``"torch"``,
            the torch network (the same outputs within float32 rounding, slower).
        onnx: with ``backend="onnx"``, the ``.onnx`` file exported from this model
            (``dad3d export onnx``); ``None`` exports the model once into a cache
            (:func:`~dad3dheads.inference.onnx_backend.cached_export`, about half a
            minute the first time, said on stderr).
        onnx_threads: onnxruntime's intra-op threads (default 1; ``None``: one per core).
        torch_threads: torch's intra-op threads while predicting (default 1, restored
            after; ``None``: torch's own setting).
    """

    def __init__(
        self,
        model: HeadRegressor,
        detector: Any = None,
        batch_size: int = 16,
        focal_length: float | None = None,
        flip: bool = True,
        landmarks: str = "fused",
        jaw: str = "contour",
        zooms: Sequence[float] = (1.0,),
        shift: float | None = None,
        detect_max_pixels: int = DEFAULT_DETECT_SIZE * DEFAULT_DETECT_SIZE,
        backend: str = "onnx",
        onnx: str | Path | None = None,
        onnx_threads: int | None = 1,
        torch_threads: int | None = 1,
    ) -> None:
        if backend not in BACKENDS:
            raise InputError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if onnx is not None and backend != "onnx":
            raise InputError(f"{onnx}: an ONNX file is used by backend='onnx' only")
        if focal_length is not None and not focal_length > 0:
            raise InputError(
                f"focal_length must be a positive number of pixels, got {focal_length}"
            )
        for name, n in (("onnx_threads", onnx_threads), ("torch_threads", torch_threads)):
            if n is not None and not (isinstance(n, int) and n >= 1):
                raise InputError(f"{name} must be a whole number of at least 1 or None, got {n!r}")
        if jaw not in JAW_LINES:
            raise InputError(f"jaw must be one of {JAW_LINES}, got {jaw!r}")
        self.jaw = jaw
        self.zooms = check_zooms(zooms)
        self.shift = DEFAULT_SHIFT if shift is None else float(shift)
        self.shifts = diagonal_shifts(self.shift)
        if landmarks not in LANDMARK_SOURCES:
            raise InputError(f"landmarks must be one of {LANDMARK_SOURCES}, got {landmarks!r}")
        self.model = model.eval()
        model.warn_if_focal_unused(focal_length)
        self._detector = detector
        self.detect_max_pixels = detect_max_pixels
        self.batch_size = batch_size
        self.focal_length = focal_length
        self.flip = flip
        self.landmarks = landmarks
        self.size = int(model.image_size)
        a = model.assets
        faces = np.asarray(a.faces)
        self.faces = faces
        self._sets = {"191": a.keypoints_191, "445": a.keypoints_445}
        self.face_frame = model.face_frame()
        self._contour: JawContour | None = None
        if jaw == "contour":
            template = model.layer.v_template.T.double().cpu().numpy()
            self._contour = JawContour.for_model(template, a)
        self.backend = backend
        self.onnx_threads = onnx_threads
        self.torch_threads = torch_threads
        self._network = (
            OnnxNetwork.for_model(model, onnx, onnx_threads) if backend == "onnx" else None
        )

    @classmethod
    def load(cls, checkpoint: str | Path | None = None, **kwargs: Any) -> Predictor:
        """From a checkpoint, a shipped model's name (``"synthetic"``), or the shipped
        default model when ``checkpoint`` is ``None``."""
        from ..model.checkpoint import load_model
        from .default_model import resolve_checkpoint

        return cls(load_model(resolve_checkpoint(checkpoint)), **kwargs)

    @property
    def detector(self) -> Any:
        if self._detector is None:
            self._detector = RetinaFaceDetector()
        return self._detector

    def detect(self, image: np.ndarray) -> list[Detection]:
        """The detector's faces of ``image``, in its pixels (found on a reduced copy of a
        large image)."""
        return detect_reduced(self.detector, image, self.detect_max_pixels)

    def predict(
        self,
        image: np.ndarray,
        boxes: Sequence[tuple[float, float, float, float]] | None = None,
        name: str = "",
        box_kind: str = "face",
    ) -> ImagePrediction:
        """All heads of one image; ``boxes`` ``[x, y, w, h]`` skip detection.

        ``box_kind``: ``"face"`` (a detector-style face box, mapped by
        :func:`~dad3dheads.inference.detector.face_to_head_box`) or ``"head"``
        (a dataset-style head box, used as is).
        """
        return self.predict_many(
            [image], [boxes] if boxes is not None else None, [name], box_kind=box_kind
        )[0]

    def predict_many(
        self,
        images: Sequence[np.ndarray],
        boxes: Sequence[Sequence[tuple[float, float, float, float]] | None] | None = None,
        names: Sequence[str] | None = None,
        box_kind: str = "face",
    ) -> list[ImagePrediction]:
        """Several images, their crops run through the network together in batches.

        Torch runs on ``torch_threads`` threads here (default one, restored after): its
        work is small (with the ONNX backend crops, views and decoding; with torch the
        network too), and a second thread, spin-waiting after each step, took a core from
        onnxruntime's. On this project's shared 2-core machine a ``--fast`` photo took
        134 ms at the median under load with two torch threads and 22 ms with one (21-23
        ms either way when nothing else ran).
        """
        if box_kind not in ("face", "head"):
            raise InputError(f"box_kind must be 'face' or 'head', got {box_kind!r}")
        with _torch_threads(self.torch_threads):
            return self._predict_many(images, boxes, names, box_kind)

    def _predict_many(
        self,
        images: Sequence[np.ndarray],
        boxes: Sequence[Sequence[tuple[float, float, float, float]] | None] | None,
        names: Sequence[str] | None,
        box_kind: str,
    ) -> list[ImagePrediction]:
        """:meth:`predict_many`'s work: detect, crop, run in batches, collect per image."""
        jobs: list[_Job] = []
        crops: list[np.ndarray] = []
        for i, image in enumerate(images):
            image = _as_rgb_uint8(image)
            given = None if boxes is None else boxes[i]
            if given is None:
                dets = self.detect(image)
            else:
                dets = [Detection(bbox=_box(b), score=1.0) for b in given]
            H, W = image.shape[:2]
            for d in dets:
                head = face_to_head_box(d.bbox) if box_kind == "face" else d.bbox
                box = extend_bbox(head, (EVAL_EXTENSION,) * 4, (W, H))
                T = head_crop_transform(box, self.size)
                crops.append(crop_image(image, T, self.size))
                jobs.append(_Job(i, d, head, T))
        results = [
            ImagePrediction(
                image=(names[i] if names else ""),
                size=(int(im.shape[1]), int(im.shape[0])),
                heads=[],
            )
            for i, im in enumerate(images)
        ]
        for start in range(0, len(crops), self.batch_size):
            chunk = jobs[start : start + self.batch_size]
            sizes = [results[j.image_index].size for j in chunk]
            heads = self._run(np.stack(crops[start : start + len(chunk)]), chunk, sizes)
            for job, h in zip(chunk, heads, strict=True):
                results[job.image_index].heads.append(h)
        return results

    @torch.no_grad()
    def _run(
        self, crops: np.ndarray, jobs: Sequence[_Job], sizes: Sequence[tuple[int, int]]
    ) -> list[HeadPrediction]:
        """``(B, S, S, 3)`` crops in [0, 1], their jobs and image sizes -> one prediction each."""
        x = normalize_images(torch.from_numpy(crops).permute(0, 3, 1, 2))
        placed = CropBatch.stack([j.transform for j in jobs])
        size_t = torch.tensor(sizes, dtype=torch.float64)
        res = infer(
            self.model,
            x,
            placed,
            size_t,
            focal=self.focal_length,
            flip=self.flip,
            landmarks=self.landmarks,
            zooms=self.zooms,
            shifts=self.shifts,
            network=self._network,
        )
        v_model, crop_pts, p = res.vertices, res.crop_points, res.params
        R = res.rotation.double()
        R_view = res.rotation_net.double()
        focal: list[float | None] = (
            [None] * len(jobs) if res.focal is None else [float(f) for f in res.focal]
        )
        A = torch.as_tensor(self.face_frame, dtype=R.dtype)
        euler = torch.rad2deg(matrix_to_euler(R @ A.T, EULER_CONVENTION))
        flip = GRAPHICS_TO_VISION.to(torch.float64)
        heads = []
        for b, job in enumerate(jobs):
            pts = job.transform.invert(crop_pts[b].double())
            posed = pose_vertices(v_model[b].double(), R[b])
            mesh = posed @ flip.T  # vision -> graphics frame (x right, y up, z to the viewer)
            sets = {
                k: (None if idx is None else pts[torch.as_tensor(idx)][:, :2].numpy())
                for k, idx in self._sets.items()
            }
            lm68_3d = job.transform.invert(res.landmarks[b].double()).numpy()
            lm68 = lm68_3d
            if self._contour is not None:
                lm68 = lm68_3d.copy()
                lm68[:17] = self._contour.march(pts.numpy(), R[b].numpy(), lm68_3d[:17])
            heads.append(
                HeadPrediction(
                    bbox=job.detection.bbox,
                    score=job.detection.score,
                    head_box=job.head_box,
                    landmarks_68=lm68,
                    landmarks_68_3d=lm68_3d,
                    landmarks_191=sets["191"],
                    landmarks_445=sets["445"],
                    vertices=pts.numpy(),
                    mesh_vertices=mesh.numpy(),
                    rotation_matrix=R[b].numpy(),
                    rotation_view=R_view[b].numpy(),
                    focal_length=focal[b],
                    euler_deg=dict(
                        zip(("yaw", "pitch", "roll"), (float(a) for a in euler[b]), strict=True)
                    ),
                    translation=[
                        *(float(t) for t in res.translation[b]),
                        float(p.translation[b, 2]),
                    ],
                    scale=float(res.scale[b, 0]),
                    face_frame=self.face_frame,
                    crop=job.transform,
                    params={
                        "shape": p.shape[b].tolist(),
                        "expression": p.expression[b].tolist(),
                        "jaw": p.jaw[b].tolist(),
                        "rotation_6d": p.rotation[b].tolist(),
                    },
                )
            )
        return heads


@contextmanager
def _torch_threads(n: int | None) -> Iterator[None]:
    """torch on ``n`` intra-op threads inside the block, as before after it (``None``:
    unchanged)."""
    if n is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _box(b: Sequence[float]) -> tuple[float, float, float, float]:
    """A given ``[x, y, w, h]`` box as four floats."""
    x, y, w, h = (float(v) for v in b)
    return (x, y, w, h)


def _as_rgb_uint8(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise InputError(f"expected an (H, W, 3) RGB image, got shape {image.shape}")
    image = image[..., :3]
    if image.dtype != np.uint8:
        if np.issubdtype(image.dtype, np.floating) and image.max() <= 1.0:
            image = image * 255.0
        image = np.clip(image, 0, 255).round().astype(np.uint8)
    return np.ascontiguousarray(image)
