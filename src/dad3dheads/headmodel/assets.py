"""Topology assets of a head model: triangles, vertex sets, landmark embeddings.

For FLAME these come from a directory laid out like the authors' release
(``model_training/model/static/``; see ``docs/conventions.md`` and the README):

==========================================  ===================================
``flame_mesh_faces.pt``                     (9976, 3) triangles
``head_indices.npy``                        "head" set (3669), Z_n and 3D losses
``flame_indices/{face,head,eyeballs,...}``  named vertex sets
``flame_static_embedding.pkl``              51 inner landmarks (face, barycentric)
``flame_dynamic_embedding.npy``             79 yaw rows x 17 contour landmarks
``indices_2d.npy``                          the 191 keypoints, in order
``face_keypoints/keypoints_191/*.npy``      191 keypoints by region
``face_keypoints/keypoints_445/*.npy``      445 keypoints by region (+ cheeks)
==========================================  ===================================

The benchmark's 68 landmarks are the 17 contour points of the dynamic
embedding's row 0 (frontal, whatever the pose) followed by the 51 static
points; each is a barycentric combination of its triangle's vertices.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from ..defaults import ASSETS_ENV
from ..errors import InputError
from .errors import HeadModelFileError
from .model import HeadModelData
from .safe_pickle import load_npy_pickle, safe_load_pickle

__all__ = [
    "ALIGNMENT_KEYPOINTS_68",
    "ASSETS_ENV",
    "HeadAssets",
    "LandmarkEmbedding",
    "assets_from_model",
    "assets_to_extras",
]

#: The 7 alignment keypoints as indices into the 68 landmarks: outer/inner eye
#: corners, nose base, mouth corners.
ALIGNMENT_KEYPOINTS_68 = (36, 39, 42, 45, 33, 48, 54)
_VERTEX_SET_FILES = ("face", "head", "eyeballs", "face_w_ears")


@dataclass(frozen=True, eq=False)
class LandmarkEmbedding:
    """Landmarks on a mesh surface: a triangle and barycentric weights each.

    Attributes:
        face_index: ``(L,)`` triangle per landmark.
        barycentric: ``(L, 3)`` weights of the triangle's three vertices.
    """

    face_index: np.ndarray
    barycentric: np.ndarray

    def __len__(self) -> int:
        return int(self.face_index.shape[0])

    def vertex_weights(self, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(L, 3)`` vertex indices and ``(L, 3)`` weights."""
        return faces[self.face_index], self.barycentric

    def apply(self, vertices: Tensor, faces: Tensor) -> Tensor:
        """Landmark positions from ``(*, V, 3)`` vertices: ``(*, L, 3)``."""
        idx = faces[torch.as_tensor(self.face_index, dtype=torch.long, device=faces.device)]
        w = torch.as_tensor(self.barycentric, dtype=vertices.dtype, device=vertices.device)
        corners = vertices[..., idx, :]  # (*, L, 3, 3)
        return (corners * w[..., None]).sum(-2)


@dataclass(frozen=True, eq=False)
class HeadAssets:
    """Topology of one head model (FLAME from the authors' files, or the open model).

    Attributes:
        num_vertices: the mesh's vertex count these indices refer to.
        faces: ``(F, 3)`` triangles.
        vertex_sets: named vertex-index arrays (``head``, ``face``, ``eyeballs``...).
        landmarks_68: the benchmark's 68 landmarks.
        contour_rows: optional ``(R, 17)`` face indices and ``(R, 17, 3)``
            barycentrics of the dynamic contour (FLAME: 79 yaw rows).
        keypoints_191, keypoints_445: ordered vertex indices.
        regions_191, regions_445: the same keypoints by region name
            (``regions_445`` also holds the cheeks, not part of the 445 set).
        source: where the assets were read from.
    """

    num_vertices: int
    faces: np.ndarray
    vertex_sets: dict[str, np.ndarray]
    landmarks_68: LandmarkEmbedding
    keypoints_191: np.ndarray | None = None
    keypoints_445: np.ndarray | None = None
    regions_191: dict[str, np.ndarray] = field(default_factory=dict)
    regions_445: dict[str, np.ndarray] = field(default_factory=dict)
    contour_rows: LandmarkEmbedding | None = None
    source: str = ""

    @property
    def alignment_keypoints(self) -> tuple[int, ...]:
        """The 7 alignment keypoints, as indices into the 68 landmarks."""
        return ALIGNMENT_KEYPOINTS_68

    def vertex_set(self, name: str) -> np.ndarray:
        try:
            return self.vertex_sets[name]
        except KeyError:
            raise KeyError(
                f"no vertex set {name!r} in {self.source or 'these assets'}; "
                f"available: {', '.join(sorted(self.vertex_sets))}"
            ) from None

    def landmarks68(self, vertices: Tensor) -> Tensor:
        """The 68 landmarks of ``(*, V, 3)`` vertices: ``(*, 68, 3)``."""
        self.check_vertices(vertices.shape[-2])
        faces = torch.as_tensor(self.faces, dtype=torch.long, device=vertices.device)
        return self.landmarks_68.apply(vertices, faces)

    def keypoints7(self, vertices: Tensor) -> Tensor:
        """The 7 alignment keypoints ``(*, 7, 3)``."""
        return self.landmarks68(vertices)[..., list(ALIGNMENT_KEYPOINTS_68), :]

    def check_vertices(self, count: int) -> None:
        if count != self.num_vertices:
            raise InputError(
                f"the head assets from {self.source or '?'} index a {self.num_vertices}-vertex "
                f"mesh, got {count} vertices"
            )

    def check_model(self, num_vertices: int, model_name: str) -> None:
        """Raise if a head model's vertex count does not match these assets."""
        if num_vertices != self.num_vertices:
            raise HeadModelFileError(
                self.source or "assets",
                f"these assets index a {self.num_vertices}-vertex mesh but the head model "
                f"{model_name} has {num_vertices} vertices",
            )

    # ------------------------------------------------------------------ loaders
    @classmethod
    def from_directory(cls, directory: str | Path | None = None) -> HeadAssets:
        """Read the authors' FLAME index files from ``directory`` (or ``DAD3D_ASSETS``)."""
        if directory is None:
            env = os.environ.get(ASSETS_ENV)
            if not env:
                raise HeadModelFileError(
                    "assets",
                    f"no asset directory given and {ASSETS_ENV} is not set. Point it at the "
                    "authors' index files (model_training/model/static in a clone of "
                    "PinataFarms/DAD-3DHeads)",
                )
            directory = env
        root = Path(directory)
        if not root.is_dir():
            raise HeadModelFileError(root, "asset directory not found")
        faces = _load_faces(root / "flame_mesh_faces.pt")
        num_vertices = 5023
        if faces.max() >= num_vertices:
            raise HeadModelFileError(
                root / "flame_mesh_faces.pt", f"indexes vertex {faces.max()}, FLAME has 5023"
            )
        sets: dict[str, np.ndarray] = {"head": _index_file(root / "head_indices.npy", num_vertices)}
        for name in _VERTEX_SET_FILES:
            path = root / "flame_indices" / f"{name}.npy"
            key = "head_3457" if name == "head" else name
            sets[key] = _index_file(path, num_vertices)
        static = _embedding_dict(root / "flame_static_embedding.pkl", safe_load_pickle)
        dynamic = _embedding_dict(root / "flame_dynamic_embedding.npy", load_npy_pickle)
        s_idx, s_bc = static
        d_idx, d_bc = dynamic
        if s_idx.shape != (51,) or s_bc.shape != (51, 3):
            raise HeadModelFileError(
                root / "flame_static_embedding.pkl",
                f"expected 51 landmarks ((51,) and (51, 3)), got {s_idx.shape} and {s_bc.shape}",
            )
        if d_idx.ndim != 2 or d_idx.shape[1] != 17 or d_bc.shape != (*d_idx.shape, 3):
            raise HeadModelFileError(
                root / "flame_dynamic_embedding.npy",
                f"expected (R, 17) and (R, 17, 3), got {d_idx.shape} and {d_bc.shape}",
            )
        for path, idx in (
            (root / "flame_static_embedding.pkl", s_idx),
            (root / "flame_dynamic_embedding.npy", d_idx),
        ):
            if idx.max() >= faces.shape[0]:
                raise HeadModelFileError(
                    path, f"triangle index {idx.max()} >= {faces.shape[0]} faces"
                )
        lmk68 = LandmarkEmbedding(
            face_index=np.concatenate([d_idx[0], s_idx]),
            barycentric=np.concatenate([d_bc[0], s_bc]),
        )
        kp191 = _index_file(root / "indices_2d.npy", num_vertices)
        regions_191 = _regions(root / "face_keypoints" / "keypoints_191", num_vertices)
        regions_445 = _regions(root / "face_keypoints" / "keypoints_445", num_vertices)
        kp445 = np.concatenate([v for k, v in regions_445.items() if not k.startswith("cheeks/")])
        return cls(
            num_vertices=num_vertices,
            faces=faces,
            vertex_sets=sets,
            landmarks_68=lmk68,
            keypoints_191=kp191,
            keypoints_445=kp445,
            regions_191=regions_191,
            regions_445=regions_445,
            contour_rows=LandmarkEmbedding(d_idx, d_bc),
            source=str(root),
        )


def _load_faces(path: Path) -> np.ndarray:
    if not path.is_file():
        raise HeadModelFileError(path, "missing: expected the (9976, 3) FLAME triangle tensor")
    try:
        t = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise HeadModelFileError(path, f"not a readable torch tensor file ({exc})") from exc
    arr = np.asarray(t.numpy() if isinstance(t, torch.Tensor) else t, dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise HeadModelFileError(path, f"expected (F, 3) triangles, got {arr.shape}")
    return arr


def _index_file(path: Path, num_vertices: int) -> np.ndarray:
    if not path.is_file():
        raise HeadModelFileError(path, "missing: expected a vertex-index .npy file")
    arr = load_npy_pickle(path)
    if not isinstance(arr, np.ndarray) or arr.ndim != 1 or arr.dtype.kind not in "iu":
        shape = getattr(arr, "shape", type(arr).__name__)
        raise HeadModelFileError(path, f"expected a 1-D integer index array, got {shape}")
    if arr.size and (arr.min() < 0 or arr.max() >= num_vertices):
        raise HeadModelFileError(path, f"indices must lie in 0..{num_vertices - 1}")
    return arr.astype(np.int64)


def _embedding_dict(path: Path, loader: object) -> tuple[np.ndarray, np.ndarray]:
    if not path.is_file():
        raise HeadModelFileError(
            path, "missing: expected a landmark embedding (lmk_face_idx, lmk_b_coords)"
        )
    raw = loader(path)  # type: ignore[operator]
    if not isinstance(raw, dict) or "lmk_face_idx" not in raw or "lmk_b_coords" not in raw:
        raise HeadModelFileError(path, "expected a dict with 'lmk_face_idx' and 'lmk_b_coords'")
    return (
        np.asarray(raw["lmk_face_idx"], dtype=np.int64),
        np.asarray(raw["lmk_b_coords"], dtype=np.float64),
    )


def _regions(directory: Path, num_vertices: int) -> dict[str, np.ndarray]:
    """``file_stem/region`` -> indices, files sorted by name, regions in file order."""
    if not directory.is_dir():
        raise HeadModelFileError(directory, "missing: expected a directory of keypoint .npy files")
    out: dict[str, np.ndarray] = {}
    for path in sorted(directory.glob("*.npy")):
        raw = load_npy_pickle(path)
        if not isinstance(raw, dict):
            raise HeadModelFileError(path, "expected a pickled dict of region -> vertex indices")
        for name, idx in raw.items():
            arr = np.asarray(idx, dtype=np.int64).reshape(-1)
            if arr.size and (arr.min() < 0 or arr.max() >= num_vertices):
                raise HeadModelFileError(
                    path, f"region {name!r}: indices outside 0..{num_vertices - 1}"
                )
            out[f"{path.stem}/{name}"] = arr
    if not out:
        raise HeadModelFileError(directory, "no keypoint .npy files found")
    return out


# ---------------------------------------------------------------- model extras
_EXTRA_SET = "vertex_set:"
_EXTRA_LMK_FACE = "landmarks68:face_index"
_EXTRA_LMK_BARY = "landmarks68:barycentric"
_EXTRA_KP = "keypoints:"
_EXTRA_REGION = "region"


def assets_to_extras(assets: HeadAssets) -> dict[str, np.ndarray]:
    """The arrays that store ``assets`` inside a head-model ``.npz`` file."""
    out = {f"{_EXTRA_SET}{k}": v for k, v in assets.vertex_sets.items()}
    out[_EXTRA_LMK_FACE] = assets.landmarks_68.face_index
    out[_EXTRA_LMK_BARY] = assets.landmarks_68.barycentric
    if assets.keypoints_191 is not None:
        out[f"{_EXTRA_KP}191"] = assets.keypoints_191
    if assets.keypoints_445 is not None:
        out[f"{_EXTRA_KP}445"] = assets.keypoints_445
    for key, idx in assets.regions_191.items():
        out[f"{_EXTRA_REGION}191:{key}"] = idx
    for key, idx in assets.regions_445.items():
        out[f"{_EXTRA_REGION}445:{key}"] = idx
    return out


def assets_from_model(data: HeadModelData) -> HeadAssets:
    """Assets stored inside a head model (the project's ``.npz`` format)."""
    ex = data.extras
    if _EXTRA_LMK_FACE not in ex or _EXTRA_LMK_BARY not in ex:
        raise HeadModelFileError(
            data.source or data.name,
            "this head model carries no landmark embedding ('landmarks68:*'); for FLAME, "
            f"pass the authors' index files (--assets DIR or {ASSETS_ENV})",
        )
    sets = {
        k[len(_EXTRA_SET) :]: np.asarray(v, np.int64)
        for k, v in ex.items()
        if k.startswith(_EXTRA_SET)
    }
    lmk = LandmarkEmbedding(
        np.asarray(ex[_EXTRA_LMK_FACE], np.int64), np.asarray(ex[_EXTRA_LMK_BARY], np.float64)
    )
    if len(lmk) != 68 or lmk.barycentric.shape != (68, 3):
        raise HeadModelFileError(data.source or data.name, f"expected 68 landmarks, got {len(lmk)}")
    if lmk.face_index.max() >= data.faces.shape[0]:
        raise HeadModelFileError(data.source or data.name, "landmark triangle index out of range")
    kp = {
        k: np.asarray(ex[f"{_EXTRA_KP}{k}"], np.int64)
        for k in ("191", "445")
        if f"{_EXTRA_KP}{k}" in ex
    }
    regions: dict[str, dict[str, np.ndarray]] = {"191": {}, "445": {}}
    for key, value in ex.items():
        for n in ("191", "445"):
            prefix = f"{_EXTRA_REGION}{n}:"
            if key.startswith(prefix):
                regions[n][key[len(prefix) :]] = np.asarray(value, np.int64)
    return HeadAssets(
        num_vertices=data.num_vertices,
        faces=np.asarray(data.faces, np.int64),
        vertex_sets=sets,
        landmarks_68=lmk,
        keypoints_191=kp.get("191"),
        keypoints_445=kp.get("445"),
        regions_191=regions["191"],
        regions_445=regions["445"],
        source=data.source or data.name,
    )
