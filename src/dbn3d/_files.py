"""What kind of file a path is, before anything reads it.

A FIFO blocks its reader until a writer comes, and a device (``/dev/zero``, ``/dev/urandom``)
never ends: a reader of clouds, images or models given one (directly or through a symbolic link)
would hang or fill the memory. Every reader asks :func:`not_a_regular_file` first.
"""

from __future__ import annotations

import os
import stat

from .errors import CloudFormatError

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))


def not_a_regular_file(path: str | os.PathLike) -> str | None:
    """Why ``path`` (its symbolic links followed) is no file to read, e.g. ``"a FIFO (named pipe)"``;
    None for a regular file, and for a path that does not exist (the reader's own error names it)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    if stat.S_ISREG(mode):
        return None
    return next((what for test, what in _KINDS if test(mode)), "not a regular file")


def require_regular_file(path: str | os.PathLike) -> None:
    """:class:`~dbn3d.errors.CloudFormatError` naming ``path`` when it is no file to read."""
    what = not_a_regular_file(path)
    if what:
        raise CloudFormatError(path, f"is {what}, not a file")
