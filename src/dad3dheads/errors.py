"""The project's own error types: what ``dad3d`` reports as a one-line user error.

Every error the library raises about its input (a file, an argument, a config
value) is a :class:`InputError` (also a ``ValueError``, so ``except ValueError``
keeps working) or one of its subclasses, and names the file or option and what
was expected. Anything else reaching the command line is a bug: ``dad3d``
shows its traceback and asks for a report.
"""

from __future__ import annotations


class Dad3dError(Exception):
    """Base of the errors dad3dheads raises on purpose."""


class InputError(Dad3dError, ValueError):
    """Bad input: a file, an argument or a setting that is not what was expected."""


class UsageError(InputError):
    """A command line that asks for nothing to be done, or for options that do not go
    together: ``dad3d`` reports it like argparse does, with exit status 2."""
