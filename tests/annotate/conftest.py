"""Fixtures of the annotation tool's tests: photos, projects (on SQLite, or on either back
end: ``any_project``), a client, a known head, a PostgreSQL server (:mod:`.postgres`)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from .postgres import pg_cluster, pg_url  # noqa: F401 (fixtures)

W, H = 320, 240
#: the name the ``client`` fixture's edits are made under (every edit must name one)
ANNOTATOR = "tester"


def write_photos(folder: Path, count: int = 3) -> list[Path]:
    """``count`` distinct small photos (different content, so different names)."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(len(str(folder)))
    out = []
    for i in range(count):
        img = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        img[: 10 + i] = i  # distinct content even for equal seeds
        path = folder / f"photo{i}.{'png' if i % 2 == 0 else 'jpg'}"
        Image.fromarray(img).save(path)
        out.append(path)
    return out


@pytest.fixture(scope="session")
def head():
    """The open head model's shared context (its fitter built once per session)."""
    from dad3dheads.annotate.head import shared_head

    return shared_head("open")


@pytest.fixture(scope="session")
def template_project(tmp_path_factory):
    """A three-photo project made once; tests copy it (``project``)."""
    from dad3dheads.annotate.project import init_project

    d = tmp_path_factory.mktemp("annotate")
    write_photos(d / "photos")
    init_project(d / "proj", d / "photos", suggest=False)
    return d / "proj"


@pytest.fixture
def project(template_project, tmp_path) -> Path:
    dst = tmp_path / "proj"
    shutil.copytree(template_project, dst)
    return dst


@pytest.fixture(params=["sqlite", "postgresql"])
def backend(request) -> str:
    """The store's back end: each test that takes it runs on both."""
    return str(request.param)


@pytest.fixture
def any_project(backend, template_project, tmp_path, request) -> Path:
    """A three-photo project on ``backend`` (PostgreSQL: a new database of the session's
    server, its URL in ``project.json``)."""
    if backend == "sqlite":
        dst = tmp_path / "proj"
        shutil.copytree(template_project, dst)
        return dst
    from dad3dheads.annotate.project import init_project

    url = request.getfixturevalue("pg_url")
    write_photos(tmp_path / "photos")
    init_project(tmp_path / "proj", tmp_path / "photos", suggest=False, database=url)
    return tmp_path / "proj"


@pytest.fixture
def client(project, head):
    from fastapi.testclient import TestClient

    from dad3dheads.annotate.server import create_app

    with TestClient(create_app(project), headers={"X-Annotator": ANNOTATOR}) as c:
        yield c


def known_head(head, yaw_deg: float = 20.0, width: int = W, height: int = H):
    """A head with a non-trivial identity, expression and pose in a ``width x height``
    image."""
    truth = head.fitter.initial(width, height)
    truth.rotation = (
        truth.rotation @ Rotation.from_euler("yx", [yaw_deg, 8], degrees=True).as_matrix()
    )
    truth.shape[:4] = [0.8, -0.4, 0.3, 0.2]
    truth.expression[:2] = [0.3, 0.1]
    return truth


def pins_of(head, truth, count: int = 24, seed: int = 0, noise: float = 0.0) -> list[dict]:
    """Pins on visible face vertices of ``truth``, at their exact projections (+ noise)."""
    mesh = head.fitter.mesh(truth)
    pix, _ = truth.project(mesh)
    vis = np.asarray(head.mesh(truth)["visible"], bool)
    face = np.asarray(head.assets.vertex_sets["face"])
    candidates = face[vis[face]]
    rng = np.random.default_rng(seed)
    idx = rng.choice(candidates, count, replace=False)
    jitter = rng.normal(0, noise, (count, 2)) if noise else np.zeros((count, 2))
    return [
        {"vertex": int(v), "x": float(pix[v, 0] + j[0]), "y": float(pix[v, 1] + j[1])}
        for v, j in zip(idx, jitter, strict=True)
    ]
