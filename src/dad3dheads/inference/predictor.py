"""Heads in an image: detect, crop, run DAD-3DNet, map everything back to the image.

>>> from dad3dheads import Predictor
>>> predictor = Predictor.load()            # dad3d predict's model and settings
>>> heads = predictor("photo.jpg")          # a path, a PIL image or (H, W, 3) uint8 RGB
>>> heads[0].landmarks_68                   # (68, 2) image pixels, x right, y down

Detection runs on a reduced copy of an image above ``detect_max_pixels`` pixels
(512 x 512 by default; :func:`~dad3dheads.inference.detector.detect_reduced`), its
boxes scaled back;
each head is then cropped from the image at full resolution, reading only the
part its crop covers. Every coordinate is in the given image's pixels.

The crop is the dataset's evaluation preprocessing
(:func:`~dad3dheads.preprocess.head_crop`, as
:class:`~dad3dheads.data.torch_dataset.DAD3DHeadsDataset` with ``train=False``):
the head box extended by 10 % per side, clamped to the image, longest side
resized to the model's input size, centre-padded. Every output is mapped back
through that exact crop transform.

The default (:data:`DEFAULT_SETTINGS`, what ``dad3d predict`` runs): the mirror flip
(two views per face, run as one batch), on a CPU the network as its exported ONNX graph
in onnxruntime (``backend="onnx"``, :mod:`dad3dheads.inference.onnx_backend`; the torch
network's outputs within float32 rounding, every test-time view included) on one
intra-op thread, and detection on a copy of at most
:data:`~dad3dheads.inference.detector.DEFAULT_DETECT_SIZE` squared pixels (512 x 512:
RetinaFace's anchor range, faces from 1/32 of the photo's side). On a CUDA device the
torch network runs there (``backend="torch"``; the ONNX graph runs on the CPU only).
``backend="torch"`` runs the torch network on a CPU too (the checkpoint is exported
once into a cache otherwise). :data:`FAST_SETTINGS` is the fast path
(``Predictor.load("fast")``, ``dad3d predict --fast``): one view, detection on a copy of
at most :data:`FAST_DETECT_SIZE` squared pixels (``docs/inference.md`` has their speed
and accuracy).

Nothing here changes torch's global thread count while predicting; ``torch_threads``
sets it once, when the predictor is made, and only when it is given.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, TypeAlias

import numpy as np
import torch

from ..defaults import DEFAULT_SHIFT, JAW_LINES, LANDMARK_SOURCES
from ..errors import InputError
from ..geometry.crop import CropBatch, CropTransform
from ..geometry.euler import matrix_to_euler
from ..geometry.projection import GRAPHICS_TO_VISION
from ..headjson import EULER_CONVENTION, HeadRecord
from ..headmodel.contour import JawContour
from ..headmodel.posing import pose_vertices
from ..model.regressor import HeadRegressor
from ..preprocess import head_crop, normalize_images
from .detector import (
    DEFAULT_DETECT_SIZE,
    Detection,
    FaceDetector,
    RetinaFaceDetector,
    detect_reduced,
    face_to_head_box,
)
from .onnx_backend import BACKENDS, OnnxNetwork
from .tta import CropInference, check_zooms, diagonal_shifts, infer

if TYPE_CHECKING:
    from PIL.Image import Image as PILImage

__all__ = [
    "DEFAULT_SETTINGS",
    "FAST_DETECT_SIZE",
    "FAST_SETTINGS",
    "PRESETS",
    "HeadPrediction",
    "ImageInput",
    "ImagePrediction",
    "Predictor",
    "as_rgb_image",
    "resolve_device",
]

#: what :class:`Predictor` takes as an image: a file path (read as displayed, EXIF
#: orientation applied), a PIL image, or an array (:func:`as_rgb_image`)
ImageInput: TypeAlias = "str | Path | PILImage | np.ndarray"

#: ``Predictor()``'s / ``dad3d predict``'s settings (the values of its defaults): the
#: mirror flip, the backend for the device (``None``: ONNX on a CPU, torch on CUDA), the
#: device (``auto``: CUDA when there is one), one onnxruntime thread, detection at 512 px.
#: One thread because this network is small: on a 2-core machine a second thread gained
#: nothing when the machine was quiet and, when another process held a core, the two
#: threads waited on each other (``docs/results.md``, "Speed")
DEFAULT_SETTINGS: dict[str, Any] = {
    "flip": True,
    "shift": DEFAULT_SHIFT,
    "backend": None,
    "device": "auto",
    "onnx_threads": 1,
    "detect_max_pixels": DEFAULT_DETECT_SIZE * DEFAULT_DETECT_SIZE,
}
#: the fast path's detection size: a photo of more than this squared pixels is detected
#: on a copy reduced by a whole factor (a 512 x 600 photo on 170 x 200, a 640 x 480
#: frame on 213 x 160); faces under about 16 px in that copy are missed
FAST_DETECT_SIZE = 256
#: ``Predictor.load("fast")`` / ``dad3d predict --fast`` (with the shipped ``fast``
#: model): one network pass per face (no mirror, no shifts, one zoom), the default
#: backend (ONNX on a CPU), detection on a reduced copy
FAST_SETTINGS: dict[str, Any] = {
    "flip": False,
    "shift": 0.0,
    "zooms": (1.0,),
    "detect_max_pixels": FAST_DETECT_SIZE * FAST_DETECT_SIZE,
}
#: :meth:`Predictor.load`'s names that mean a model AND its settings: ``default`` (the
#: shipped default model, ``dad3d predict``), ``fast`` (the shipped 96 px model and
#: :data:`FAST_SETTINGS`, ``dad3d predict --fast``); name -> (shipped model, settings)
PRESETS: dict[str, tuple[str, dict[str, Any]]] = {
    "default": ("default", {}),
    "fast": ("fast", FAST_SETTINGS),
}


@dataclass
class HeadPrediction:
    """One head, everything in original-image pixels unless said otherwise: continuous
    coordinates, origin at the image's top-left corner, x right, y down (a pixel's centre
    is at ``+0.5``; ``docs/conventions.md`` section 5). Arrays are float64 numpy.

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
        mesh_vertices: ``(V, 3)`` the mesh turned by the head rotation (not
            translated), in head-model units (metres) in the graphics frame (x right,
            y up, z toward the viewer): what the OBJ holds.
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
        euler_deg: ``{"yaw", "pitch", "roll"}`` in degrees, the ``dad3d`` convention
            (``docs/conventions.md`` section 7: positive yaw turns the face to image
            right, positive pitch looks down, positive roll tilts the head to image
            left), of the face-frame pose ``rotation_matrix @ face_frame.T`` (0, 0, 0: the face's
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

    def record(self) -> HeadRecord:
        """The head as its JSON holds it (:class:`~dad3dheads.headjson.HeadRecord`)."""
        return HeadRecord(
            bbox=self.bbox,
            score=self.score,
            head_box=self.head_box,
            landmarks_68=self.landmarks_68,
            landmarks_68_3d=self.landmarks_68_3d,
            landmarks_191=self.landmarks_191,
            landmarks_445=self.landmarks_445,
            rotation_matrix=self.rotation_matrix,
            rotation_matrix_view=self.rotation_view,
            rotation_matrix_face=self.pose_rotation(),
            euler_deg=self.euler_deg,
            focal_length=self.focal_length,
            translation=self.translation,
            scale=self.scale,
            crop=self.crop,
            params=self.params,
        )

    def to_json(self) -> dict[str, Any]:
        """The head's JSON object (``docs/inference.md``); it reads back with
        :meth:`HeadRecord.from_json <dad3dheads.headjson.HeadRecord.from_json>`."""
        return self.record().to_json()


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
    """A trained DAD-3DNet plus a face detector: heads in an image, in its pixels.

    ``Predictor.load()`` gives ``dad3d predict``'s model and settings, ``Predictor.load("fast")``
    those of ``dad3d predict --fast`` (:meth:`load`). Call it on an image
    (``predictor(image)``: its heads) or use :meth:`predict` / :meth:`predict_many`.
    Images (:func:`as_rgb_image`): a path, a PIL image, or an ``(H, W, 3)`` RGB array,
    uint8 in 0-255 or float in [0, 1] (anything else is refused).

    Thread-safe: one predictor may serve several threads, its calls run one at a time
    (a lock); for work in parallel make one predictor per thread. Nothing is changed
    outside it while it predicts (torch's thread count included: ``torch_threads``).

    Args:
        model: a :class:`~dad3dheads.model.regressor.HeadRegressor` (from a checkpoint:
            :func:`~dad3dheads.model.checkpoint.load_model`).
        detector: a :class:`~dad3dheads.inference.detector.FaceDetector`, any callable
            ``image -> faces`` (each a :class:`~dad3dheads.inference.detector.Detection`
            or an ``(x, y, w, h[, score])`` face box in pixels); RetinaFace by default,
            created on first use.
        detect_max_pixels: an image with more pixels is given to the detector
            reduced by an integer factor, its detections scaled back
            (:func:`~dad3dheads.inference.detector.detect_reduced`); default 512 x 512
            (:data:`~dad3dheads.inference.detector.DEFAULT_DETECT_SIZE`): a face under
            16 px in that copy, under 1/32 to 1/16 of the photo's side, is missed
            (``2048 * 2048`` finds them down to 1/128).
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
        device: where the network runs: ``"auto"`` (default: the first CUDA device when
            torch sees one and the backend is not ``"onnx"``, else the CPU), ``"cpu"``,
            ``"cuda"`` or ``"cuda:N"``; a CUDA device torch does not see is an
            ``InputError``. Detection, cropping and the outputs stay on the CPU.
        backend: ``None`` (default): ``"onnx"`` on the CPU, ``"torch"`` on CUDA.
            ``"onnx"``: the network's exported graph in onnxruntime on the CPU, all of a
            batch's test-time views as one batch
            (:class:`~dad3dheads.inference.onnx_backend.OnnxNetwork`); ``"torch"``: the
            torch network (the same outputs within float32 rounding; slower on a CPU).
        onnx: with the ONNX backend, the ``.onnx`` file exported from this model
            (``dad3d export onnx``); ``None`` exports the model once into a cache
            (:func:`~dad3dheads.inference.onnx_backend.cached_export`, about half a
            minute the first time, said on stderr).
        onnx_threads: onnxruntime's intra-op threads (default 1; ``None``: one per core);
            the predictor's own session, nothing global.
        torch_threads: ``None`` (default): torch's thread count is left alone. A number:
            ``torch.set_num_threads(torch_threads)`` once, here; that setting is torch's,
            for the whole process (``dad3d predict`` asks for 1).
    """

    def __init__(
        self,
        model: HeadRegressor,
        detector: FaceDetector | None = None,
        batch_size: int = 16,
        focal_length: float | None = None,
        flip: bool = True,
        landmarks: str = "fused",
        jaw: str = "contour",
        zooms: Sequence[float] = (1.0,),
        shift: float | None = None,
        detect_max_pixels: int = DEFAULT_DETECT_SIZE * DEFAULT_DETECT_SIZE,
        device: str | torch.device = "auto",
        backend: str | None = None,
        onnx: str | Path | None = None,
        onnx_threads: int | None = 1,
        torch_threads: int | None = None,
    ) -> None:
        if backend is not None and backend not in BACKENDS:
            raise InputError(f"backend must be one of {BACKENDS} or None, got {backend!r}")
        if onnx is not None and backend not in (None, "onnx"):
            raise InputError(f"{onnx}: an ONNX file is used by backend='onnx' only")
        self.device = resolve_device(device, "onnx" if onnx is not None else backend)
        on_cuda = self.device.type == "cuda"
        if backend is None:
            backend = "torch" if on_cuda and onnx is None else "onnx"
        if backend == "onnx" and on_cuda:
            raise InputError(
                f"device {str(device)!r}: the ONNX backend runs on the CPU only; use "
                "backend='torch' on CUDA, or device='cpu'"
            )
        if focal_length is not None and not focal_length > 0:
            raise InputError(
                f"focal_length must be a positive number of pixels, got {focal_length}"
            )
        for name, n in (("onnx_threads", onnx_threads), ("torch_threads", torch_threads)):
            if n is not None and not (isinstance(n, int) and n >= 1):
                raise InputError(f"{name} must be a whole number of at least 1 or None, got {n!r}")
        if detector is not None and not isinstance(detector, FaceDetector):
            raise InputError(
                f"detector must be callable (image -> faces, a FaceDetector), got "
                f"{type(detector).__name__}"
            )
        if jaw not in JAW_LINES:
            raise InputError(f"jaw must be one of {JAW_LINES}, got {jaw!r}")
        self.jaw = jaw
        self.zooms = check_zooms(zooms)
        self.shift = DEFAULT_SHIFT if shift is None else float(shift)
        self.shifts = diagonal_shifts(self.shift)
        if landmarks not in LANDMARK_SOURCES:
            raise InputError(f"landmarks must be one of {LANDMARK_SOURCES}, got {landmarks!r}")
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
        self.model = model.eval().to(self.device)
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
        self._lock = threading.Lock()

    @classmethod
    def load(cls, checkpoint: str | Path | None = None, **settings: Any) -> Predictor:
        """A predictor of a shipped model or a checkpoint.

        ``checkpoint``: ``None`` or ``"default"``: the shipped default model with
        ``dad3d predict``'s settings; ``"fast"``: the shipped 96 px model with
        :data:`FAST_SETTINGS` (``dad3d predict --fast``); another shipped model's name
        (``"synthetic"``, :data:`~dad3dheads.inference.default_model.MODELS`) or a path
        (a ``dad3d train`` checkpoint): that model with the default settings.
        ``settings``: :class:`Predictor`'s keyword arguments, over the preset's.
        """
        from ..model.checkpoint import load_model
        from .default_model import resolve_checkpoint

        preset: dict[str, Any] = {}
        if checkpoint is None or (isinstance(checkpoint, str) and checkpoint in PRESETS):
            name, preset = PRESETS["default" if checkpoint is None else str(checkpoint)]
            checkpoint = name
        return cls(load_model(resolve_checkpoint(checkpoint)), **{**preset, **settings})

    @property
    def detector(self) -> FaceDetector:
        if self._detector is None:
            self._detector = RetinaFaceDetector()
        return self._detector

    def detect(self, image: ImageInput) -> list[Detection]:
        """The detector's faces of ``image``, in its pixels (found on a reduced copy of a
        large image)."""
        return detect_reduced(self.detector, as_rgb_image(image), self.detect_max_pixels)

    def __call__(
        self,
        image: ImageInput,
        boxes: Sequence[Sequence[float]] | None = None,
        *,
        box_kind: str = "face",
        focal_length: float | None = None,
    ) -> list[HeadPrediction]:
        """The heads of ``image`` (:class:`HeadPrediction`, each in the image's pixels;
        empty when no face is found): :meth:`predict`'s ``heads``."""
        return self.predict(image, boxes, box_kind=box_kind, focal_length=focal_length).heads

    def predict(
        self,
        image: ImageInput,
        boxes: Sequence[Sequence[float]] | None = None,
        name: str | None = None,
        box_kind: str = "face",
        focal_length: float | None = None,
    ) -> ImagePrediction:
        """All heads of one image; ``boxes`` ``[x, y, w, h]`` (pixels) skip detection.

        ``name``: the result's ``image`` (default: the path given, else ``""``).
        ``box_kind``: ``"face"`` (a detector-style face box, mapped by
        :func:`~dad3dheads.inference.detector.face_to_head_box`) or ``"head"``
        (a dataset-style head box, used as is). ``focal_length``: this image's camera
        (pixels), for this call only (default: the predictor's).
        """
        return self.predict_many(
            [image],
            [boxes] if boxes is not None else None,
            [name] if name is not None else None,
            box_kind=box_kind,
            focal_length=focal_length,
        )[0]

    def predict_many(
        self,
        images: Sequence[ImageInput],
        boxes: Sequence[Sequence[Sequence[float]] | None] | None = None,
        names: Sequence[str] | None = None,
        box_kind: str = "face",
        focal_length: float | None = None,
    ) -> list[ImagePrediction]:
        """Several images, their crops run through the network together in batches
        (``boxes``: per image, its boxes or ``None`` to detect; ``names``: the results'
        ``image``, default the paths given; ``focal_length``: these images' camera, for
        this call only)."""
        if box_kind not in ("face", "head"):
            raise InputError(f"box_kind must be 'face' or 'head', got {box_kind!r}")
        if focal_length is not None and not focal_length > 0:
            raise InputError(
                f"focal_length must be a positive number of pixels, got {focal_length}"
            )
        if names is None:
            names = [str(im) if isinstance(im, (str, Path)) else "" for im in images]
        arrays = [as_rgb_image(im) for im in images]
        focal = self.focal_length if focal_length is None else float(focal_length)
        with self._lock:
            return self._predict_many(arrays, boxes, names, box_kind, focal)

    def _predict_many(
        self,
        images: Sequence[np.ndarray],
        boxes: Sequence[Sequence[Sequence[float]] | None] | None,
        names: Sequence[str],
        box_kind: str,
        focal: float | None,
    ) -> list[ImagePrediction]:
        """:meth:`predict_many`'s work: detect, crop, run in batches, collect per image."""
        jobs: list[_Job] = []
        crops: list[np.ndarray] = []
        for i, image in enumerate(images):
            given = None if boxes is None else boxes[i]
            if given is None:
                dets = detect_reduced(self.detector, image, self.detect_max_pixels)
            else:
                dets = [Detection(bbox=_box(b), score=1.0) for b in given]
            for d in dets:
                head = face_to_head_box(d.bbox) if box_kind == "face" else d.bbox
                crop, T = head_crop(image, head, self.size)
                crops.append(crop)
                jobs.append(_Job(i, d, head, T))
        results = [
            ImagePrediction(
                image=names[i] if names else "",
                size=(int(im.shape[1]), int(im.shape[0])),
                heads=[],
            )
            for i, im in enumerate(images)
        ]
        for start in range(0, len(crops), self.batch_size):
            chunk = jobs[start : start + self.batch_size]
            sizes = [results[j.image_index].size for j in chunk]
            heads = self._run(np.stack(crops[start : start + len(chunk)]), chunk, sizes, focal)
            for job, h in zip(chunk, heads, strict=True):
                results[job.image_index].heads.append(h)
        return results

    @torch.no_grad()
    def _run(
        self,
        crops: np.ndarray,
        jobs: Sequence[_Job],
        sizes: Sequence[tuple[int, int]],
        focal_length: float | None,
    ) -> list[HeadPrediction]:
        """``(B, S, S, 3)`` crops in [0, 1], their jobs and image sizes -> one prediction
        each (the network on :attr:`device`, everything after it on the CPU)."""
        x = normalize_images(torch.from_numpy(crops).to(self.device).permute(0, 3, 1, 2))
        placed = CropBatch.stack([j.transform for j in jobs])
        size_t = torch.tensor(sizes, dtype=torch.float64)
        res = infer(
            self.model,
            x,
            placed,
            size_t,
            focal=focal_length,
            flip=self.flip,
            landmarks=self.landmarks,
            zooms=self.zooms,
            shifts=self.shifts,
            network=self._network,
        )
        if self.device.type != "cpu":
            res = _on_cpu(res)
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


def resolve_device(device: str | torch.device, backend: str | None = None) -> torch.device:
    """The torch device of ``device``: ``"auto"`` is the first CUDA device when torch sees
    one and ``backend`` is not ``"onnx"`` (which runs on the CPU), else the CPU;
    ``"cpu"``, ``"cuda"``, ``"cuda:N"`` (or a :class:`torch.device`) as named. An
    ``InputError`` for another name, or for a CUDA device torch does not see."""
    if isinstance(device, str) and device == "auto":
        cuda = backend != "onnx" and torch.cuda.is_available()
        return torch.device("cuda" if cuda else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        dev = None
    if dev is None or dev.type not in ("cpu", "cuda"):
        raise InputError(f"device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise InputError(
                f"device {str(device)!r}: torch sees no CUDA device here (torch "
                f"{torch.__version__}, CUDA build: {torch.version.cuda or 'none'}); use "
                "device='cpu', or 'auto' to take CUDA only when there is one"
            )
        count = torch.cuda.device_count()
        if dev.index is not None and dev.index >= count:
            raise InputError(
                f"device {str(device)!r}: torch sees {count} CUDA device(s), 'cuda:0' to "
                f"'cuda:{count - 1}'"
            )
    return dev


def _on_cpu(res: CropInference) -> CropInference:
    """``res`` with every tensor (its parameters' too) moved to the CPU."""

    def cpu(v: Any) -> Any:
        if isinstance(v, torch.Tensor):
            return v.cpu()
        if v is not None and hasattr(v, "__dataclass_fields__"):
            return replace(v, **{f.name: cpu(getattr(v, f.name)) for f in fields(v)})
        return v

    out: CropInference = cpu(res)
    return out


def _box(b: Sequence[float]) -> tuple[float, float, float, float]:
    """A given ``[x, y, w, h]`` box as four floats."""
    x, y, w, h = (float(v) for v in b)
    return (x, y, w, h)


def as_rgb_image(image: ImageInput) -> np.ndarray:
    """``image`` as the ``(H, W, 3)`` uint8 RGB array the predictor works on.

    Accepted: a file path (``str`` or ``Path``: read as displayed, EXIF orientation
    applied, :func:`~dad3dheads.data.images.load_rgb`); a PIL image (converted to RGB);
    an array ``(H, W, 3)`` RGB, ``(H, W, 4)`` RGBA (the alpha dropped) or ``(H, W)``
    grey, either uint8 (0-255) or floating point with every value in [0, 1] (times 255,
    rounded). Any other array (another dtype, a float outside [0, 1] or not finite,
    another shape) is an ``InputError`` saying what was expected: a float image's
    scale is never guessed from its values.
    """
    if isinstance(image, (str, Path)):
        from ..data.images import load_rgb

        return load_rgb(image)
    if not isinstance(image, np.ndarray):
        from PIL import Image

        if not isinstance(image, Image.Image):
            raise InputError(
                f"expected an image: a path, a PIL image or an (H, W, 3) array, got "
                f"{type(image).__name__}"
            )
        image = np.asarray(image.convert("RGB"))
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] not in (3, 4) or 0 in image.shape:
        raise InputError(
            f"expected an (H, W, 3) RGB image array (or (H, W, 4) RGBA, (H, W) grey), got "
            f"shape {image.shape}"
        )
    image = image[..., :3]
    if image.dtype == np.uint8:
        return np.ascontiguousarray(image)
    if not np.issubdtype(image.dtype, np.floating):
        raise InputError(
            f"expected a uint8 image (0-255) or a float one in [0, 1], got dtype {image.dtype} "
            "(convert it, e.g. a 16-bit image with (image // 257).astype(np.uint8))"
        )
    finite = np.isfinite(image)
    values = image[finite]
    if not finite.all() or values.min() < 0.0 or values.max() > 1.0:
        span = f"{values.min():g} to {values.max():g}" if values.size else "no finite value"
        raise InputError(
            f"a float image must hold values in [0, 1] (got {span}"
            f"{', and NaN or infinity' if not finite.all() else ''}); for 0-255 values pass "
            "a uint8 array (image.astype(np.uint8))"
        )
    return np.ascontiguousarray(np.round(image * 255.0).astype(np.uint8))
