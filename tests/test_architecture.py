"""The package's imports follow the layer table of docs/architecture.md: a package imports
only packages of lower layers (imports inside functions count too), so there is no cycle
and no upward import."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "dad3dheads"


def _layers() -> dict[str, int]:
    text = (ROOT / "docs" / "architecture.md").read_text()
    layers = {}
    for layer, cell in re.findall(r"^\| (\d+) \| ([^|]+) \|", text, flags=re.M):
        for name in re.findall(r"`([^`]+)`", cell):
            layers[name] = int(layer)
    return layers


def _package(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] == "__version__":
        return "(root)"
    return parts[1]


def _type_checking_only(tree: ast.Module) -> set[int]:
    """The ids of the import nodes under a top-level ``if TYPE_CHECKING:`` of a module."""
    return {
        id(n)
        for top in tree.body
        if isinstance(top, ast.If) and getattr(top.test, "id", None) == "TYPE_CHECKING"
        for n in ast.walk(top)
        if isinstance(n, (ast.Import, ast.ImportFrom))
    }


def _imports() -> dict[tuple[str, str], list[str]]:
    """(importing package, imported package) -> the places, for every import between two
    different packages of dad3dheads. The one exception: the root's ``if TYPE_CHECKING:``
    imports, which name its lazy public API (``dad3dheads.Predictor``, ...) for type
    checkers and never run (docs/architecture.md, layer 0)."""
    found: dict[tuple[str, str], list[str]] = {}
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC.parent).with_suffix("")
        is_pkg = rel.name == "__init__"
        module = ".".join(rel.parts[:-1] if is_pkg else rel.parts)
        here = _package(module)  # dad3dheads/defaults.py: "defaults"; dad3dheads/__init__: root
        tree = ast.parse(path.read_text())
        skip = _type_checking_only(tree) if module == "dad3dheads" else set()
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = module.split(".")
                    base = parts[: len(parts) - node.level + (1 if is_pkg else 0)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                targets = [target] if node.module else [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for t in targets:
                if t.split(".")[0] != "dad3dheads":
                    continue
                there = _package(t)
                if there != here:
                    where = f"{path.relative_to(ROOT)}:{node.lineno}"
                    found.setdefault((here, there), []).append(where)
    return found


def test_the_table_names_every_package():
    layers = _layers()
    packages = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    modules = {p.stem for p in SRC.glob("*.py") if p.stem != "__init__"}
    assert packages | modules | {"(root)"} == set(layers), "docs/architecture.md's layer table"


def test_no_import_goes_up_or_sideways():
    layers = _layers()
    bad = [
        f"{a} (layer {layers[a]}) imports {b} (layer {layers[b]}): {', '.join(places)}"
        for (a, b), places in sorted(_imports().items())
        if layers[b] >= layers[a]
    ]
    assert not bad, "\n".join(bad)


def test_the_walk_sees_imports_inside_functions():
    # the command line imports the network only inside its verbs: the walk must see those
    assert ("cli", "inference") in _imports() and ("cli", "train") in _imports()
    assert ("inference", "model") in _imports()


def test_no_module_imports_the_roots_lazy_api():
    """``dad3dheads.Predictor`` (and the root's other lazy names) are for users: a module of
    the package that took them from the root would import layer 7 from layer 0."""
    import dad3dheads

    lazy = set(dad3dheads._LAZY)
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC.parent).with_suffix("")
        depth = len(rel.parts) - 1  # the level of a relative import of the root
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (
                node.module == "dad3dheads" or (node.level == depth and node.module is None)
            ):
                bad += [
                    f"{path.relative_to(ROOT)}:{node.lineno}" for a in node.names if a.name in lazy
                ]
    assert not bad, bad
