"""Named head models: a registry that packages fill, headmodel importing none of them."""

import subprocess
import sys

import numpy as np
import pytest

from dad3dheads.errors import InputError
from dad3dheads.headmodel import model as hm
from dad3dheads.headmodel import register_head_model_loader
from tests.helpers import make_flame_arrays, write_flame_pickle


@pytest.fixture
def registry(monkeypatch):
    """A private copy of the registry: what a test registers does not outlive it."""
    monkeypatch.setattr(hm, "_LOADERS", dict(hm._LOADERS))
    return hm._LOADERS


def test_a_registered_name_loads(tmp_path, registry):
    arrays = make_flame_arrays(np.array([[0, 1, 2]]), num_vertices=40)
    write_flame_pickle(tmp_path / "m.pkl", arrays)
    register_head_model_loader("mine", lambda: hm.load_flame_pickle(tmp_path / "m.pkl"))
    assert hm.load_head_model("mine").num_vertices == 40
    assert "mine" in hm.head_model_names() and "open" in hm.head_model_names()
    with pytest.raises(InputError, match=r"expected mine, open, flame:PATH"):
        hm.load_head_model("nothing")


@pytest.mark.parametrize("name", ["", "flame", "npz", "a:b", "dir/m", "m.npz", "x.pkl", " open"])
def test_names_that_would_read_as_a_spec_are_refused(name, registry):
    with pytest.raises(InputError, match="head model name"):
        register_head_model_loader(name, lambda: None)


def test_a_loader_must_be_callable(registry):
    with pytest.raises(InputError, match="callable"):
        register_head_model_loader("fine", "not a function")


def test_open_loads_through_the_builtin_table_without_a_static_import():
    """A fresh interpreter: importing headmodel leaves openhead alone; ``open`` imports
    it by its dotted name (BUILTIN_HEAD_MODELS) and openhead registers its loader."""
    code = (
        "import sys\n"
        "from dad3dheads.headmodel import load_head_model\n"
        "from dad3dheads.headmodel.model import BUILTIN_HEAD_MODELS\n"
        "assert 'dad3dheads.openhead' not in sys.modules\n"
        "assert BUILTIN_HEAD_MODELS['open'] == 'dad3dheads.openhead'\n"
        "m = load_head_model('open')\n"
        "assert 'dad3dheads.openhead' in sys.modules\n"
        "from dad3dheads.openhead import load_open_model\n"
        "assert m.metadata['content_sha256'] == load_open_model().metadata['content_sha256']\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
