"""Which optional extra a verb needs, and the one line that says so when it is missing.

The base install (``pip install dad3dheads``) runs ``Predictor``, ``dad3d predict`` on
images and video, the benchmark, ``fit``, ``export onnx`` and the ONNX backend, and the
evaluations. The rest lives in extras (``pyproject.toml``):

========== ================================================ ===============================
extra      what it adds                                     for
========== ================================================ ===============================
train      Lightning, PyYAML                                ``dad3d train``
annotate   FastAPI, Starlette, uvicorn, psycopg             ``dad3d annotate serve``, a
                                                            PostgreSQL store
synth      scikit-image (its public-domain photos)          ``dad3d synth``, ``dad3d demo``
scale      Ray, with Ray Data                               ``--ray`` of ``dad3d predict``
                                                            and ``predict-dataset``
========== ================================================ ===============================

:func:`require` checks for the extra's modules without importing them (standard
library only), so a missing extra is a :class:`MissingExtraError`: ``dad3d`` prints
its one line and exits 1, and a Python caller gets an ``ImportError`` that names the
install command.
"""

from __future__ import annotations

import importlib.util
import sys

from .errors import Dad3dError

__all__ = ["EXTRAS", "MissingExtraError", "missing_modules", "require"]

#: extra -> the top-level modules it provides, as imported
EXTRAS: dict[str, tuple[str, ...]] = {
    "train": ("lightning", "yaml"),
    "annotate": ("fastapi", "starlette", "uvicorn", "python_multipart", "psycopg"),
    "synth": ("skimage",),
    "scale": ("ray",),
}


class MissingExtraError(Dad3dError, ImportError):
    """A verb or function needs an optional extra that is not installed."""


def missing_modules(extra: str) -> list[str]:
    """The modules of ``extra`` that cannot be imported here (found without importing)."""
    if extra not in EXTRAS:
        raise KeyError(f"no extra named {extra!r}; extras: {', '.join(EXTRAS)}")
    missing = []
    for name in EXTRAS[extra]:
        if name in sys.modules:  # already imported (or, as None, blocked from import)
            if sys.modules[name] is None:
                missing.append(name)
            continue
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a broken or half-removed package
            found = False
        if not found:
            missing.append(name)
    return missing


def require(extra: str, what: str) -> None:
    """Raise :class:`MissingExtraError` naming ``what`` (``"dad3d train"``, a function)
    and the install command when a module of ``extra`` is missing."""
    missing = missing_modules(extra)
    if missing:
        raise MissingExtraError(
            f"{what} needs the [{extra}] extra: pip install 'dad3dheads[{extra}]' "
            f"(missing: {', '.join(missing)})"
        )
