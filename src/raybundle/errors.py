"""The package's own exceptions, all ValueError subclasses.

``InputError`` (and ``MissingInputError``): a bad input file, shared by every reader in ``raybundle.io``; the
command line maps it to exit code 2. ``DegenerateConfigurationError``: data that do not determine a model, raised
by the geometry solvers (``raybundle.geometry``), calibration and registration.
"""

from __future__ import annotations

import errno
import os


class InputError(ValueError):
    """A malformed or unreadable input file.

    path: the file as given; line: the 1-based line of the fault, or None when it has no single line;
    what: what was wrong, and what was expected. ``str(err)`` is ``"{path}:{line}: {what}"``, or
    ``"{path}: {what}"`` without a line, so editors and terminals can jump to the spot.
    """

    def __init__(self, path: str | os.PathLike, what: str, line: int | None = None) -> None:
        self.path = os.fspath(path)
        self.line = None if line is None else int(line)
        self.what = what
        where = self.path if self.line is None else f"{self.path}:{self.line}"
        super().__init__(f"{where}: {what}")

    def __reduce__(self):
        return (type(self), (self.path, self.what, self.line))


class MissingInputError(InputError, FileNotFoundError):
    """An input file that does not exist: both an ``InputError`` and a ``FileNotFoundError``."""

    def __init__(self, path: str | os.PathLike, what: str = "no such file", line: int | None = None) -> None:
        super().__init__(path, what, line)
        self.errno = errno.ENOENT
        self.strerror = what
        self.filename = self.path

    def __str__(self) -> str:  # OSError would otherwise format "[Errno 2] ..."
        return ValueError.__str__(self)


class DegenerateConfigurationError(ValueError):
    """The correspondences do not determine the model.

    Raised for coincident or collinear points, a planar scene or cameras with a common centre (pure rotation): the
    design matrix is rank-deficient and a whole family of models fits the data.
    """
