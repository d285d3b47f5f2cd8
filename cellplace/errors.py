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
        self.file = str(file) if file is not None else "<input>"
        self.key = key or "(top level)"
        self.message = message
        self.line = line
        where = self.file if line is None else f"{self.file}:{line}"
        super().__init__(f"{where}: {self.key}: {message}")


class UnsupportedRobotError(InputError):
    """The robot is outside the supported class (6R, spherical wrist, axes 2 and 3 parallel)."""


class InputHint(UserWarning):
    """A number that is allowed but looks like a unit mistake (metres in a millimetre file, radians
    in a degree file): the run goes on. The loaders issue it with :func:`warnings.warn`; the command
    line prints ``hint: <file>:<line>: <key path>: <message>`` on stderr (cellplace/cli/boundary.py).
    """

    def __init__(self, file, key, message, line=None):
        self.file = str(file) if file is not None else "<input>"
        self.key = key or "(top level)"
        self.message = message
        self.line = line
        where = self.file if line is None else f"{self.file}:{line}"
        super().__init__(f"{where}: {self.key}: {message}")
