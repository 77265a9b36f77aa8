"""README and code agree (issue 24): every ``dad3d`` command line the README shows names a
real verb and only flags that verb takes; the development notes match pyproject.toml."""

import argparse
import re
import shlex
import tomllib
from pathlib import Path

import pytest

from dad3dheads.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def _bash_lines(text: str) -> list[str]:
    """The ``dad3d`` lines of the README's bash blocks, continuation lines joined."""
    lines, out = [], []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        lines.extend(block.replace("\\\n", " ").splitlines())
    for line in lines:
        line = line.split("  #", 1)[0].strip()
        if line.startswith("dad3d"):
            out.append(line)
    return out


COMMANDS = _bash_lines(README)


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _resolve(tokens: list[str]) -> tuple[list[str], argparse.ArgumentParser]:
    parser, path = build_parser(), []
    for t in tokens[1:]:
        subs = _subparsers(parser)
        if t in subs:
            parser, path = subs[t], [*path, t]
        else:
            break
    return path, parser


def test_readme_shows_commands():
    assert len(COMMANDS) >= 20


@pytest.mark.parametrize("line", COMMANDS)
def test_readme_command_matches_the_parser(line):
    tokens = shlex.split(line.replace("(", " ").replace(")", " ").replace("|", " "))
    path, parser = _resolve(tokens)
    if tokens[1:] and not tokens[1].startswith("-"):
        assert path, f"README: {line!r}: {tokens[1]!r} is not a dad3d command"
    rest = tokens[len(path) + 1 :]
    if path and _subparsers(parser):
        assert rest and rest[0].startswith("-"), f"README: {line!r}: no such verb"
    known = {o for a in parser._actions for o in a.option_strings}
    if not path:
        known |= {o for a in build_parser()._actions for o in a.option_strings}
    flags = [t.split("=", 1)[0].strip("[]") for t in tokens if t.lstrip("[").startswith("--")]
    unknown = [f for f in flags if f not in known]
    assert not unknown, f"README: {line!r}: dad3d {' '.join(path)} takes no {unknown}"


def test_every_verb_is_in_the_readme():
    shown = {tuple(_resolve(shlex.split(c.replace("|", " ")))[0]) for c in COMMANDS}
    root = build_parser()
    missing = []
    for name, sub in _subparsers(root).items():
        verbs = _subparsers(sub)
        for v in verbs or [None]:
            path = (name,) if v is None else (name, v)
            if path not in shown:
                missing.append(" ".join(path))
    assert not missing, f"README shows no command line for: {missing}"


def test_mypy_scope_in_readme_is_pyprojects():
    files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]["files"]
    packages = sorted(Path(f).name for f in files)
    sentence = re.search(r"`mypy` \(types of(.*?)\)", README, flags=re.S)
    assert sentence, "README: the Development section names mypy's scope"
    named = sorted(re.findall(r"`(\w+)`", sentence.group(1)))
    assert named == packages


def test_ci_runs_the_readme_install_and_test_commands():
    ci = (ROOT / ".ci" / "run").read_text()
    assert "grep -m1 -E '^pip install ' README.md" in ci
    assert "grep -m1 -E '^pytest' README.md" in ci
    assert re.search(r"^pip install ", README, flags=re.M)
    assert re.search(r"^pytest", README, flags=re.M)
