"""Exceptions and warnings raised by dbn3d.

Every error a user can cause with a bad file or a bad argument is one of these
(or a plain ``ValueError``), so that callers and the CLI can report it in one line.
"""

from __future__ import annotations

import os


class Dbn3dError(Exception):
    """Base class of every dbn3d-specific error."""


class CloudFormatError(Dbn3dError, ValueError):
    """A point-cloud or image file is malformed or cannot be read.

    Parameters
    ----------
    path : str or os.PathLike or None
        The offending file, named in the message.
    problem : str
        What is wrong with it.
    """

    def __init__(self, path: str | os.PathLike | None, problem: str):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


class Dbn3dWarning(UserWarning):
    """A recoverable oddity in the input (for example a PCD file without header)."""
