import importlib.util
import subprocess
import sys

import numpy as np
import pytest
import torch

from dad3dheads.headmodel import HeadModelLayer, assets_from_model, load_head_model
from dad3dheads.headmodel.model import content_hash
from dad3dheads.openhead import (
    AGE_GROUPS,
    GENDERS,
    OPEN_MODEL_FILE,
    load_open_model,
    sample_identity,
)
from tests.helpers import REPO

# iBUG-68 left/right pairs (subject's right <-> left)
PAIRS = (
    [(k, 16 - k) for k in range(8)]
    + [(17 + k, 26 - k) for k in range(5)]
    + [(31, 35), (32, 34), (36, 45), (37, 44), (38, 43), (39, 42), (41, 46), (40, 47)]
    + [(48, 54), (49, 53), (50, 52), (59, 55), (58, 56), (60, 64), (61, 63), (67, 65)]
)
MIDLINE = (8, 27, 28, 29, 30, 33, 51, 57, 62, 66)


@pytest.fixture(scope="module")
def model():
    return load_open_model()


@pytest.fixture(scope="module")
def assets(model):
    return assets_from_model(model)


def test_shipped_file_is_small_and_hash_matches(model):
    assert OPEN_MODEL_FILE.stat().st_size <= 12 * 1024 * 1024
    assert content_hash(model) == model.metadata["content_sha256"]
    assert model.metadata["inputs"]["anny"] == "0.6.2"


def test_loads_through_the_same_loader_and_layer_as_flame(model):
    same = load_head_model("open")
    np.testing.assert_array_equal(same.v_template, model.v_template)
    assert model.num_shape >= 100 and model.num_expression == 52
    assert model.parents.tolist() == [-1, 0, 1, 1, 1]
    layer = HeadModelLayer(model, num_shape=100)
    out = layer(shape=torch.randn(3, 100), jaw_pose=torch.tensor([[0.3, 0, 0]] * 3))
    assert out.vertices.shape == (3, model.num_vertices, 3)
    assert torch.isfinite(out.vertices).all()


def test_frame_units_and_components(model):
    v = model.v_template
    skin = model.extras["vertex_set:skin"]
    assert 0.15 < np.ptp(v[skin, 1]) < 0.35  # metres, y up
    nose = v[skin][np.argmax(v[skin, 2])]
    assert abs(nose[0]) < 0.005 and nose[2] > 0.05  # face toward +z
    std = np.asarray(model.metadata["shape"]["std_m"])
    assert (np.diff(std) <= 1e-12).all()  # ordered by variance
    names = model.metadata["expression_names"]
    assert len(names) == 52 and "jawOpen" in names and "mouthSmileLeft" in names


def test_eyeballs_are_rigid_to_their_eye_joints(model):
    W = model.lbs_weights
    for j, key in ((3, "vertex_set:left_eyeball"), (4, "vertex_set:right_eyeball")):
        ball = model.extras[key]
        np.testing.assert_allclose(W[ball, j], 1.0)
    layer = HeadModelLayer(model, dtype=torch.float64)
    eye = torch.tensor([[0.0, 0.4, 0.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    rest, moved = layer(batch_size=1).vertices[0], layer(eye_pose=eye).vertices[0]
    ball = torch.as_tensor(model.extras["vertex_set:left_eyeball"])
    d0 = torch.cdist(rest[ball], rest[ball])
    d1 = torch.cdist(moved[ball], moved[ball])
    assert (d0 - d1).abs().max() < 1e-9  # rigid
    assert (moved[ball] - rest[ball]).norm(dim=1).max() > 1e-3  # and it moved
    other = torch.as_tensor(model.extras["vertex_set:right_eyeball"])
    assert (moved[other] - rest[other]).abs().max() < 1e-12


def test_landmarks_mirror_and_lie_on_skin(model, assets):
    lmk = assets.landmarks68(torch.as_tensor(model.v_template)[None])[0].numpy()
    mirror = np.array([-1.0, 1.0, 1.0])
    for r, left in PAIRS:
        assert np.linalg.norm(lmk[r] * mirror - lmk[left]) < 0.002, (r, left)
    for i in MIDLINE:
        assert abs(lmk[i, 0]) < 0.002, i
    skin = set(model.extras["vertex_set:skin"].tolist())
    emb = assets.landmarks_68
    assert all(set(model.faces[f].tolist()) <= skin for f in emb.face_index)
    assert (emb.barycentric >= -1e-9).all()
    np.testing.assert_allclose(emb.barycentric.sum(1), 1.0)
    # semantic order: brows above eyes above nose tip above mouth above chin
    assert lmk[19, 1] > lmk[37, 1] > lmk[30, 1] > lmk[62, 1] > lmk[8, 1]
    assert lmk[36, 0] < lmk[39, 0] < 0 < lmk[42, 0] < lmk[45, 0]
    assert lmk[0, 0] < lmk[48, 0] < lmk[54, 0] < lmk[16, 0]


def test_adult_mean_eye_corner_distances(model, assets):
    layer = HeadModelLayer(model, dtype=torch.float64)
    means = torch.as_tensor(model.extras["identity_group_means"])
    cells = model.metadata["shape"]["groups"]
    adult = means[[i for i, c in enumerate(cells) if not c.startswith("child")]].mean(0)
    v = layer(shape=adult[None]).vertices
    lmk = assets.landmarks68(v)[0]
    outer = (lmk[36] - lmk[45]).norm().item() * 1000
    inner = (lmk[39] - lmk[42]).norm().item() * 1000
    assert 85 <= outer <= 105 and 25 <= inner <= 40, (outer, inner)


def test_vertex_sets_and_191_keypoints(model, assets):
    sets = assets.vertex_sets
    skin = set(sets["skin"].tolist())
    assert set(sets["head"].tolist()) <= skin and set(sets["face"].tolist()) <= set(
        sets["head"].tolist()
    )
    assert len(sets["face"]) < len(sets["head"]) < len(skin)
    assert not set(sets["eyeballs"].tolist()) & skin
    assert assets.keypoints_191 is not None and len(assets.keypoints_191) == 191
    assert sum(len(v) for v in assets.regions_191.values()) == 191
    assert set(assets.keypoints_191.tolist()) <= skin


@pytest.mark.parametrize("age", AGE_GROUPS)
@pytest.mark.parametrize("gender", GENDERS)
def test_sampler_draws_cells(model, age, gender):
    beta = sample_identity(model, age, gender, 4, np.random.default_rng(0))
    assert beta.shape == (4, model.num_shape)
    assert np.abs(beta).max() < 10
    with pytest.raises(ValueError, match="unknown identity cell"):
        sample_identity(model, "toddler", gender, 1, np.random.default_rng(0))


def test_children_are_smaller_than_adults(model):
    layer = HeadModelLayer(model, dtype=torch.float64)
    means = torch.as_tensor(model.extras["identity_group_means"])
    v = layer(shape=means).vertices.numpy()
    skin = model.extras["vertex_set:skin"]
    height = np.ptp(v[:, skin, 1], axis=1)
    cells = model.metadata["shape"]["groups"]
    child = height[[i for i, c in enumerate(cells) if c.startswith("child")]].max()
    adult = height[[i for i, c in enumerate(cells) if c.startswith("young")]].min()
    assert child < adult


def test_appearance_colors(model):
    from dad3dheads.openhead.appearance import vertex_colors

    c = vertex_colors(model, tone=3, seed=1)
    assert c.shape == (model.num_vertices, 3) and (c >= 0).all() and (c <= 1).all()
    lips = model.extras["vertex_set:lips"]
    skin = model.extras["vertex_set:head"]
    assert c[lips, 0].mean() / c[lips, 1].mean() > c[skin, 0].mean() / c[skin, 1].mean()
    uv, fuv = model.extras["uv"], model.extras["faces_uv"]
    assert fuv.shape == model.faces.shape and uv.shape[1] == 2 and fuv.max() < len(uv)


#: the build-time modules (tools/openhead_build/), which left the package in issue 39
BUILD_MODULES = (
    "anny_source",
    "build",
    "rig",
    "surface",
    "topology",
    "keypoint_regions",
    "landmarks",
)


def test_the_build_code_is_not_in_the_package():
    import pkgutil

    import dad3dheads.openhead

    shipped = {m.name for m in pkgutil.iter_modules(dad3dheads.openhead.__path__)}
    assert shipped == {"appearance", "sheet"}, shipped
    build = REPO / "tools" / "openhead_build"
    assert all((build / f"{name}.py").is_file() for name in BUILD_MODULES)


def test_the_runtime_never_imports_the_build_code_or_anny():
    """The command line, a head-model load and the open model's appearance and sampler:
    nothing of tools/ nor anny in ``sys.modules``."""
    code = (
        "import sys, numpy as np\n"
        "import dad3dheads.cli.main\n"
        "from dad3dheads.headmodel import load_head_model\n"
        "from dad3dheads.openhead import sample_identity\n"
        "from dad3dheads.openhead.appearance import vertex_colors\n"
        "m = load_head_model('open')\n"
        "sample_identity(m, 'young', 'female', 1, np.random.default_rng(0))\n"
        "vertex_colors(m, tone=3)\n"
        f"tools = {str(REPO / 'tools')!r}\n"
        "bad = sorted(n for n, mod in list(sys.modules.items()) if n.split('.')[0] in "
        "('anny', 'openhead_build', 'tools') or str(getattr(mod, '__file__', None))"
        ".startswith(tools))\n"
        "print(len(sys.modules), bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    count, bad = out.stdout.split(" ", 1)
    assert int(count) > 100 and bad.strip() == "[]", out.stdout


def test_the_build_code_imports_from_its_new_place():
    """tools/openhead_build/ as tools/build_openhead.py imports it (its folder on the path)."""
    code = (
        "import sys; sys.path.insert(0, 'tools')\n"
        "from openhead_build.build import BuildSettings, build_model, content_hash\n"
        "from openhead_build.topology import add_topology\n"
        "from dad3dheads.headmodel.model import content_hash as runtime_hash\n"
        "from dad3dheads.openhead import load_open_model\n"
        "m = load_open_model()\n"
        "assert content_hash(m) == runtime_hash(m) == m.metadata['content_sha256']\n"
        "print('anny' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO
    )
    assert out.stdout.strip() == "False"  # anny is imported only when extracting


@pytest.mark.slow
def test_rebuild_at_tiny_sample_count(tmp_path):
    if importlib.util.find_spec("anny") is None:
        pytest.skip('anny is a build-time dependency: pip install -e ".[build-openhead]"')
    out = tmp_path / "tiny.npz"
    subprocess.run(
        [
            sys.executable,
            str(REPO / "tools" / "build_openhead.py"),
            "--samples-per-group",
            "4",
            "--num-shape",
            "20",
            "--out",
            str(out),
        ],
        check=True,
    )
    tiny = load_head_model(f"npz:{out}")
    shipped = load_open_model()
    assert tiny.num_vertices == shipped.num_vertices and tiny.num_shape == 20
    assert tiny.num_expression == 52
    assert content_hash(tiny) == tiny.metadata["content_sha256"]
    np.testing.assert_array_equal(tiny.faces, shipped.faces)
