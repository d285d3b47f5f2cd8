"""Domain errors. The command-line layer turns them into one-line messages."""

from __future__ import annotations

__all__ = [
    "CellplaceError",
    "InputError",
    "InputHint",
    "UnsupportedRobotError",
]


class CellplaceError(Exception):
    """Base class of every error cellplace reports to a user."""


class InputError(CellplaceError):
    """Bad input: a file, key path and what was expected.

    ``str(err)`` is ``<file>: <key path>: <message>``, the line the CLI prints
    after ``Error: ``.
    """

    def __init__(self, file, key, message, line=None):
        super().__init__(_located(self, file, key, message, line))


class UnsupportedRobotError(InputError):
    """The robot is outside the supported class (6R, spherical wrist, axes 2 and 3 parallel)."""


class InputHint(UserWarning):
    """A number that is allowed but looks like a unit mistake (metres in a millimetre file, radians
    in a degree file): the run goes on. The loaders issue it with :func:`warnings.warn`; the command
    line prints ``hint: <file>:<line>: <key path>: <message>`` on stderr (cellplace/cli/boundary.py).
    """

    def __init__(self, file, key, message, line=None):
        super().__init__(_located(self, file, key, message, line))


def _located(err, file, key, message, line):
    """Set ``err``'s ``file``, ``key``, ``message`` and ``line``; return its text
    ``<file>[:<line>]: <key path>: <message>`` (an input error's and a hint's)."""
    err.file = str(file) if file is not None else "<input>"
    err.key = key or "(top level)"
    err.message = message
    err.line = line
    where = err.file if line is None else f"{err.file}:{line}"
    return f"{where}: {err.key}: {message}"
