"""Dependencies by use: the base install runs every base verb, each extra's verbs say which
extra they need, and pyproject.toml's lists agree with what the code imports.

The real base install (``pip install .``, no extras) is checked by ``.ci/run``; here the
optional modules are hidden from a child interpreter instead, so the check runs in any
development environment.
"""

from __future__ import annotations

import importlib.metadata
import pkgutil
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

import dad3dheads
from dad3dheads.extras import EXTRAS, MissingExtraError, missing_modules, require

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
OPTIONAL = PYPROJECT["project"]["optional-dependencies"]
#: modules that import an extra's packages at import time, by design
EXTRA_MODULES = {
    "dad3dheads.annotate.server": "annotate",
    "dad3dheads.annotate.uploads": "annotate",
    "dad3dheads.train": "train",
}


def _name(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def _hidden_interpreter(code: str, hide: list[str]) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a child Python in which the top-level modules ``hide`` cannot be
    imported (as in an install without their extras)."""
    prelude = f"import sys\nfor _m in {hide!r}:\n    sys.modules[_m] = None\n"
    return subprocess.run(
        [sys.executable, "-c", prelude + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )


def _all_hidden() -> list[str]:
    return sorted({m for mods in EXTRAS.values() for m in mods} - {"yaml"})


def test_dev_holds_every_extra_and_the_tools():
    dev = {_name(r) for r in OPTIONAL["dev"]}
    for extra in EXTRAS:
        assert {_name(r) for r in OPTIONAL[extra]} <= dev, f"[dev] lacks part of [{extra}]"
    assert {"pytest", "ruff", "mypy"} <= dev


def test_each_extra_module_belongs_to_a_package_that_extra_declares():
    providers = importlib.metadata.packages_distributions()
    base = {_name(r) for r in PYPROJECT["project"]["dependencies"]}
    for extra, modules in EXTRAS.items():
        declared = {_name(r) for r in OPTIONAL[extra]}
        for module in modules:
            dists = {d.lower().replace("_", "-") for d in providers.get(module, [])}
            assert dists & declared, f"{module} ({dists}) is not declared by [{extra}]"
            assert not dists & base, f"{module} is in the base install and in [{extra}]"


def test_what_the_package_imports_is_declared():
    """Every third-party top-level module imported under src/ is provided by a declared
    distribution (base or an extra), and every declared base distribution is imported."""
    providers = importlib.metadata.packages_distributions()
    declared = {_name(r) for r in PYPROJECT["project"]["dependencies"]}
    for extra in EXTRAS:
        declared |= {_name(r) for r in OPTIONAL[extra]}
    pattern = re.compile(r"^\s*(?:import|from)\s+([A-Za-z_]\w*)", re.M)
    imported: set[str] = set()
    for path in (ROOT / "src" / "dad3dheads").rglob("*.py"):
        if path.stem == "anny_source":  # build-time only ([build-openhead])
            continue
        imported |= set(pattern.findall(path.read_text()))
    third_party = {m for m in imported if m in providers and m != "dad3dheads"}
    used = set()
    for module in sorted(third_party - set(sys.stdlib_module_names)):
        dists = {d.lower().replace("_", "-") for d in providers[module]}
        assert dists & declared, f"src/ imports {module} ({dists}), which no list declares"
        used |= dists
    assert not declared - used, f"declared but never imported: {sorted(declared - used)}"


def test_base_modules_import_without_any_extra():
    modules = sorted(
        m.name
        for m in pkgutil.walk_packages(dad3dheads.__path__, "dad3dheads.")
        if not any(m.name == e or m.name.startswith(e + ".") for e in EXTRA_MODULES)
    )
    assert "dad3dheads.inference.predictor" in modules and "dad3dheads.cli.main" in modules
    code = f"""
    import importlib
    for name in {modules!r}:
        importlib.import_module(name)
    for name in {_all_hidden()!r}:
        assert name not in sys.modules or sys.modules[name] is None, name
    print("ok", len({modules!r}))
    """
    done = _hidden_interpreter(code, _all_hidden())
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("ok")


@pytest.mark.parametrize(
    ("argv", "extra"),
    [
        (["train", "--no-progress"], "train"),
        (["synth", "--out", "nowhere", "--train", "1"], "synth"),
        (["demo", "--out", "nowhere"], "synth"),
        (["annotate", "serve", "nowhere"], "annotate"),
    ],
)
def test_a_verb_without_its_extra_says_which_in_one_line(argv, extra, tmp_path):
    code = f"""
    from dad3dheads.cli.main import main
    raise SystemExit(main({argv!r}))
    """
    done = _hidden_interpreter(code, list(EXTRAS[extra]))
    assert done.returncode == 1, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert f"dad3d {argv[0]}: error: dad3d " in lines[0]
    assert f"needs the [{extra}] extra: pip install 'dad3dheads[{extra}]'" in lines[0]


def test_importing_an_extra_module_without_it_is_an_import_error_with_the_command():
    done = _hidden_interpreter(
        """
        try:
            import dad3dheads.train
        except ImportError as exc:
            print(type(exc).__name__, exc)
        """,
        ["lightning"],
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("MissingExtraError dad3dheads.train needs the [train] extra")
    assert "pip install 'dad3dheads[train]'" in done.stdout


def test_require_and_missing_modules(monkeypatch):
    assert missing_modules("train") == []  # the development install has every extra
    require("annotate", "x")
    monkeypatch.setitem(sys.modules, "skimage", None)
    assert missing_modules("synth") == ["skimage"]
    with pytest.raises(MissingExtraError, match=r"^f needs the \[synth\] extra"):
        require("synth", "f")
    with pytest.raises(KeyError):
        missing_modules("nope")
