"""The built-in open head model (CC0-derived from anny's MakeHuman / MPFB2 assets).

The model ships as ``openhead/data/openhead.npz`` in the project's FLAME-layout
format; :func:`load_open_model` reads it through the same loader as any
``.npz`` head model. ``anny`` is needed only to REBUILD it
(``tools/build_openhead.py``), never at run time.

Identity coefficients: the cell means of the (age group, gender) cells the
model was built from are stored as coefficient vectors; residual components
are N(0, 1) within a cell. :func:`sample_identity` draws heads of a given age
group and gender that way.

Importing this package registers the model as ``open`` with
:func:`dad3dheads.headmodel.model.register_head_model_loader`, so that
``load_head_model("open")`` reads it (headmodel imports this package by name,
from its table of built-in head models, the first time ``open`` is asked for).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..headmodel.model import HeadModelData, load_npz, register_head_model_loader

__all__ = [
    "AGE_GROUPS",
    "GENDERS",
    "OPEN_MODEL_FILE",
    "identity_cells",
    "load_open_model",
    "sample_identity",
]

AGE_GROUPS = ("child", "young", "middle_aged", "senior")
GENDERS = ("male", "female")


def _model_path() -> Path:
    return Path(str(resources.files(__package__).joinpath("data/openhead.npz")))


OPEN_MODEL_FILE = _model_path()


def load_open_model() -> HeadModelData:
    """The shipped open head model."""
    return load_npz(OPEN_MODEL_FILE)


register_head_model_loader("open", load_open_model)


def identity_cells(data: HeadModelData) -> list[str]:
    """Names of the model's identity cells, ``"age_group/gender"``."""
    return list(data.metadata["shape"]["groups"])


def sample_identity(
    data: HeadModelData,
    age_group: str,
    gender: str,
    n: int,
    rng: np.random.Generator,
    *,
    scale: float = 1.0,
) -> np.ndarray:
    """Identity coefficients ``(n, K)`` of heads of ``age_group`` and ``gender``.

    ``beta = cell_mean + scale * N(0, 1)`` on the residual (within-cell)
    components; the group components stay at the cell mean.
    """
    cells = identity_cells(data)
    key = f"{age_group}/{gender}"
    if key not in cells:
        raise InputError(f"unknown identity cell {key!r}; known: {', '.join(cells)}")
    means = np.asarray(data.extras["identity_group_means"], dtype=np.float64)
    is_group = np.asarray(data.extras["identity_is_group_component"]).astype(bool)
    beta = np.tile(means[cells.index(key)], (n, 1))
    noise = rng.standard_normal((n, int((~is_group).sum()))) * scale
    beta[:, ~is_group] += noise
    return beta
