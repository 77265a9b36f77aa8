"""Compare the running environment with requirements/lock.txt and requirements/no-deps.txt.

    python .ci/check_lock.py           # every installed package is locked, at its version,
                                       # and every locked package is installed (the dev install)
    python .ci/check_lock.py --subset  # every installed package is locked, at its version
                                       # (the base install: a part of the locked tree)

Exits 1 naming each difference: a package the lock lacks means the lock is stale
(``requirements/refresh``, docs/development.md).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: installed by the venv itself, or this project
IGNORED = {"pip", "dad3dheads"}


def normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def pins(path: Path) -> dict[str, str]:
    found = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)", line)
        if not m:
            raise SystemExit(f"{path}: not a NAME==VERSION line: {line!r}")
        found[normalise(m.group(1))] = m.group(2)
    return found


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subset", action="store_true", help="installed packages are a part of it")
    args = ap.parse_args()
    locked = pins(ROOT / "requirements" / "lock.txt") | pins(ROOT / "requirements" / "no-deps.txt")
    installed = {
        normalise(d.metadata["Name"]): d.version for d in importlib.metadata.distributions()
    }
    problems = []
    for name, version in sorted(installed.items()):
        if name in IGNORED:
            continue
        if name not in locked:
            problems.append(f"{name}=={version} is installed but not in the lock")
        elif locked[name] != version:
            problems.append(f"{name}=={version} is installed, the lock has {locked[name]}")
    if not args.subset:
        problems += [
            f"{name}=={v} is locked but not installed"
            for name, v in sorted(locked.items())
            if name not in installed
        ]
    for p in problems:
        print(f"lock check: {p}", file=sys.stderr)
    if problems:
        print("lock check: this environment is not the locked one", file=sys.stderr)
        return 1
    kind = "a part of" if args.subset else "exactly"
    count = len(installed.keys() - IGNORED)
    print(f"lock check: {count} packages, {kind} the lock")
    return 0


if __name__ == "__main__":
    sys.exit(main())
