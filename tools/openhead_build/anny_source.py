"""Stage 1 of the open-head-model build: read what is needed out of ``anny``.

Only the build script imports this module, and ``anny`` (``pip install
-e ".[build-openhead]"``) is imported inside its functions, never at run time.
Everything is returned as plain float64 numpy arrays (:class:`AnnySource`) so
that stage 2 (:mod:`.build`) is pure numpy.

Fixes applied on top of anny 0.6.2:

* anny's head topology lists ``eye_back.L`` twice and never ``eye_back.R``
  (the right eyeball loses its back half); the build selects all nine head
  labels correctly, in a cache directory of its own (anny's cache key covers
  its arguments, not this patch).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dad3dheads.errors import InputError

log = logging.getLogger(__name__)

ANNY_VERSION = "0.6.2"
HEAD_LABELS = (
    "head",
    "eye_cavity.R",
    "eye_cavity.L",
    "mouth_cavity",
    "eye_front.L",
    "eye_back.L",
    "eye_front.R",
    "eye_back.R",
    "tongue",
)
#: local-change slider groups that shape the head (neck / torso sliders dropped)
HEAD_SLIDER_PREFIXES = (
    "head-",
    "eyes-",
    "r-eye",
    "l-eye",
    "ears-",
    "r-ear",
    "l-ear",
    "mouth-",
    "nose-",
    "cheek-",
    "l-cheek",
    "r-cheek",
    "chin-",
    "forehead-",
    "eyebrows-",
)
#: prior mean of some head sliders (others are centred at 0). MakeHuman's default
#: palpebral fissure is ~22 mm wide, narrower than adult norms (~28-30 mm,
#: Farkas 1994) with wide-set inner corners; widening the eye opening brings the
#: adult mean's outer / inner canthal distances near the norms (~88 / ~37 mm).
SLIDER_PRIOR_MEAN = {"l-eye-scale-incr": 0.8, "r-eye-scale-incr": 0.8}
SLIDER_STD = 0.25

#: age groups of the dataset, as morphological ages in years (anny's WHO-calibrated mapping)
AGE_GROUP_YEARS = {
    "child": (5.0, 12.0),
    "young": (18.0, 35.0),
    "middle_aged": (36.0, 59.0),
    "senior": (60.0, 85.0),
}
GENDER_RANGES = {"male": (0.0, 0.15), "female": (0.85, 1.0)}


@dataclass
class AnnySource:
    """Arrays read from anny, in anny's frame (Z up, face toward -Y, metres)."""

    faces: np.ndarray  # (F, 3)
    uv: np.ndarray  # (T, 2)
    faces_uv: np.ndarray  # (F, 3)
    face_labels: dict[str, np.ndarray]  # label -> (F,) bool
    bone_labels: list[str]
    bone_parents: np.ndarray  # (64,)
    bone_weights: np.ndarray  # (V, 64) dense skinning weights
    identity_vertices: np.ndarray  # (N, V, 3) rest vertices of sampled identities
    identity_bone_heads: np.ndarray  # (N, 64, 3)
    identity_group: np.ndarray  # (N,) index into groups
    groups: list[str]  # "age/gender"
    neutral_vertices: np.ndarray  # (V, 3) the default identity
    neutral_bone_heads: np.ndarray  # (64, 3)
    expression_names: list[str]
    expression_offsets: np.ndarray  # (52, V, 3) on the default identity
    masks: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (H, W) uint8 UV masks
    versions: dict[str, str] = field(default_factory=dict)

    def save(self, path: Path) -> None:
        # Any: a ``**`` argument must also fit savez's ``allow_pickle: bool``
        arrays: dict[str, Any] = {
            "faces": self.faces,
            "uv": self.uv,
            "faces_uv": self.faces_uv,
            "bone_parents": self.bone_parents,
            "bone_weights": self.bone_weights,
            "identity_vertices": self.identity_vertices,
            "identity_bone_heads": self.identity_bone_heads,
            "identity_group": self.identity_group,
            "neutral_vertices": self.neutral_vertices,
            "neutral_bone_heads": self.neutral_bone_heads,
            "expression_offsets": self.expression_offsets,
            "bone_labels": np.array(self.bone_labels),
            "groups": np.array(self.groups),
            "expression_names": np.array(self.expression_names),
            "versions": np.array([f"{k}={v}" for k, v in self.versions.items()]),
        }
        arrays.update({f"label:{k}": v for k, v in self.face_labels.items()})
        arrays.update({f"mask:{k}": v for k, v in self.masks.items()})
        np.savez(path, **arrays)

    @classmethod
    def load(cls, path: Path) -> AnnySource:
        z = np.load(path, allow_pickle=False)
        return cls(
            faces=z["faces"],
            uv=z["uv"],
            faces_uv=z["faces_uv"],
            face_labels={k[6:]: z[k] for k in z.files if k.startswith("label:")},
            bone_labels=[str(s) for s in z["bone_labels"]],
            bone_parents=z["bone_parents"],
            bone_weights=z["bone_weights"],
            identity_vertices=z["identity_vertices"],
            identity_bone_heads=z["identity_bone_heads"],
            identity_group=z["identity_group"],
            groups=[str(s) for s in z["groups"]],
            neutral_vertices=z["neutral_vertices"],
            neutral_bone_heads=z["neutral_bone_heads"],
            expression_names=[str(s) for s in z["expression_names"]],
            expression_offsets=z["expression_offsets"],
            masks={k[5:]: z[k] for k in z.files if k.startswith("mask:")},
            versions=dict(str(s).split("=", 1) for s in z["versions"]),
        )


def _patched_head_selection() -> None:
    import anny.models.full_model as full_model
    import anny.models.model_transforms as model_transforms
    from anny.face_segmentation import get_face_segmentation_mask

    def faces_to_keep(base_data, submodel):  # type: ignore[no-untyped-def]
        if submodel != "head":
            raise InputError(f"the open-head build only patches the head submodel, got {submodel}")
        return get_face_segmentation_mask(model_transforms.edit_mesh(base_data), list(HEAD_LABELS))

    full_model._faces_to_keep_from_submodel = faces_to_keep


def _head_model() -> Any:
    """anny's head model (head rig and topology, every slider and expression), float64."""
    import anny

    return anny.Anny(
        rig="makehuman-head",
        topology="head",
        local_changes="all",
        facial_actions="all",
        phenotypes="all",
        pose_parameterization="local-bone",
    ).double()


def _face_labels(model: Any) -> dict[str, np.ndarray]:
    """``(F,)`` bool mask of the faces of each of :data:`HEAD_LABELS`."""
    from anny.face_segmentation import get_face_segmentation_mask

    return {
        label: get_face_segmentation_mask(model, [label]).cpu().numpy().astype(bool)
        for label in HEAD_LABELS
    }


def _rig(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """Dense ``(V, bones)`` skinning weights and the bones' parents (root's is -1)."""
    V = model.template_vertices.shape[0]
    weights = np.zeros((V, model.bone_count))
    idx = model.vertex_bone_indices.cpu().numpy()
    w = model.vertex_bone_weights.cpu().numpy()
    np.add.at(weights, (np.repeat(np.arange(V), idx.shape[1]), idx.ravel()), w.ravel())
    parents = np.array(model.bone_parents, dtype=np.int64)
    parents[0] = -1
    return weights, parents


def _neutral_and_expressions(model: Any) -> tuple[Any, list[str], list[np.ndarray]]:
    """The default identity (head sliders at their prior mean) and its expressions.

    Returns:
        anny's output for the default identity, the expression names and each
        expression's ``(V, 3)`` rest-vertex offset from it.
    """
    import torch

    f64 = torch.float64
    prior_kwargs = {k: torch.tensor([v], dtype=f64) for k, v in SLIDER_PRIOR_MEAN.items()}
    neutral = model(local_changes_kwargs=prior_kwargs)
    base = neutral["rest_vertices"][0]
    expr_names = list(model.facial_action_labels)
    offsets = []
    for name in expr_names:
        v = model(
            local_changes_kwargs=prior_kwargs, facial_actions={name: torch.ones(1, dtype=f64)}
        )["rest_vertices"][0]
        offsets.append((v - base).cpu().numpy())
    return neutral, expr_names, offsets


def _cell_distribution(model: Any, years: tuple[float, float], gender: tuple[float, float]) -> Any:
    """anny's shape distribution of one (age group, gender) cell: uniform in both."""
    import torch
    from anny.shape_distribution import SimpleShapeDistribution

    f64 = torch.float64
    lo, hi = years
    glo, ghi = gender
    return SimpleShapeDistribution(
        model,
        morphological_age_distribution=torch.distributions.Uniform(
            torch.tensor(lo, dtype=f64), torch.tensor(hi, dtype=f64)
        ),
        gender_distribution=torch.distributions.Uniform(
            torch.tensor(glo, dtype=f64), torch.tensor(ghi, dtype=f64)
        ),
    )


def _sample_batch(
    model: Any, dist: Any, sliders: list[str], n: int, gen: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` identities of one cell: rest vertices ``(n, V, 3)`` and bone heads.

    Phenotypes come from the cell's distribution, ethnicity mixes from a
    Dirichlet, and the head sliders from a clipped normal about their prior mean.
    """
    import torch

    f64 = torch.float64
    _, pheno = dist.sample(n)
    eth = gen.dirichlet(np.full(3, 0.7), size=n)
    for k, key in enumerate(("african", "asian", "caucasian")):
        pheno[key] = torch.as_tensor(eth[:, k], dtype=f64)
    prior = np.array([SLIDER_PRIOR_MEAN.get(name, 0.0) for name in sliders])
    slider_values = np.clip(prior + gen.normal(0.0, SLIDER_STD, size=(n, len(sliders))), -1, 1)
    local = {s: torch.as_tensor(slider_values[:, j], dtype=f64) for j, s in enumerate(sliders)}
    out = model(phenotype_kwargs=pheno, local_changes_kwargs=local)
    return out["rest_vertices"].cpu().numpy(), out["rest_bone_heads"].cpu().numpy()


def _sample_identities(
    model: Any, samples_per_group: int, gen: np.random.Generator
) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """``samples_per_group`` identities of every (age group, gender) cell, in batches of 64.

    Returns:
        the cell names ``"age/gender"``, the identities' rest vertices
        ``(N, V, 3)`` and bone heads ``(N, bones, 3)``, and each one's cell index.
    """
    # sliders that move the head
    sliders = [s for s in model.local_change_labels if s.startswith(HEAD_SLIDER_PREFIXES)]
    groups: list[str] = []
    verts: list[np.ndarray] = []
    heads: list[np.ndarray] = []
    group_idx: list[np.ndarray] = []
    for age_name, years in AGE_GROUP_YEARS.items():
        for gender_name, gender in GENDER_RANGES.items():
            g = len(groups)
            groups.append(f"{age_name}/{gender_name}")
            dist = _cell_distribution(model, years, gender)
            for start in range(0, samples_per_group, 64):
                n = min(64, samples_per_group - start)
                batch_verts, batch_heads = _sample_batch(model, dist, sliders, n, gen)
                verts.append(batch_verts)
                heads.append(batch_heads)
                group_idx.append(np.full(n, g))
            log.info("sampled %s", groups[-1])
    return groups, np.concatenate(verts), np.concatenate(heads), np.concatenate(group_idx)


def _uv_masks() -> dict[str, np.ndarray]:
    """The MPFB2 region masks (lips, eyelids, face, ears, inside of the mouth), full size."""
    import PIL.Image
    from anny.paths import get_anny_root_dir

    root = get_anny_root_dir() / "data"
    masks = {}
    for name in ("lips", "eyelids", "face", "ears", "inside-mouth"):
        img = PIL.Image.open(root / "mpfb2" / "textures" / f"mpfb_{name}.jpg").convert("L")
        masks[name] = np.asarray(img, np.uint8)  # full resolution; stage 2 samples it
    return masks


def extract(samples_per_group: int, seed: int, cache_dir: Path | None = None) -> AnnySource:
    """Sample identities and read rig, topology, expressions and masks from anny."""
    if cache_dir is not None:
        os.environ["ANNY_CACHE_DIR"] = str(cache_dir)
    import anny
    import torch

    if anny.__version__ != ANNY_VERSION:
        raise RuntimeError(f"the build is pinned to anny {ANNY_VERSION}, found {anny.__version__}")
    _patched_head_selection()
    torch.manual_seed(seed)
    gen = np.random.default_rng(seed)
    model = _head_model()
    faces = model.get_triangular_faces().cpu().numpy().astype(np.int64)
    face_labels = _face_labels(model)
    weights, parents = _rig(model)
    with torch.no_grad():
        neutral, expr_names, offsets = _neutral_and_expressions(model)
        groups, verts, heads, group_idx = _sample_identities(model, samples_per_group, gen)
    masks = _uv_masks()
    return AnnySource(
        faces=faces,
        uv=model.texture_coordinates.cpu().numpy(),
        faces_uv=model.face_texture_coordinate_indices.cpu().numpy().astype(np.int64),
        face_labels=face_labels,
        bone_labels=list(model.bone_labels),
        bone_parents=parents,
        bone_weights=weights,
        identity_vertices=verts,
        identity_bone_heads=heads,
        identity_group=group_idx,
        groups=groups,
        neutral_vertices=neutral["rest_vertices"][0].cpu().numpy(),
        neutral_bone_heads=neutral["rest_bone_heads"][0].cpu().numpy(),
        expression_names=expr_names,
        expression_offsets=np.stack(offsets),
        masks=masks,
        versions={"anny": anny.__version__, "torch": torch.__version__, "numpy": np.__version__},
    )
