"""Errors raised for unusable head-model and asset files."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError

__all__ = ["HeadModelFileError"]


class HeadModelFileError(InputError):
    """A head-model or asset file is missing, unreadable or malformed.

    The message always starts with the file's path and says what was expected.
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")
