"""What kind of file a path is, before anything reads it.

A FIFO blocks its reader until a writer comes, and a device (``/dev/zero``, ``/dev/urandom``)
never ends: a reader of clouds, images or models given one (directly or through a symbolic link)
would hang or fill the memory. Every reader asks :func:`not_a_regular_file` first. A folder
this user cannot read is named as such (:func:`require_readable_folder`), also when it lies
deep in a dataset (:func:`walk_folders`, the one walk of a folder tree), where it would
otherwise look missing or empty.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Iterator
from pathlib import Path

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


def require_readable_folder(path: str | os.PathLike) -> None:
    """A :class:`PermissionError` naming ``path`` when it is a folder this user cannot list or enter
    (its files would otherwise be reported missing, or the folder empty); nothing for a folder
    that can be read and for anything that is no folder."""
    if not os.path.isdir(path):
        return
    try:
        with os.scandir(path) as entries:
            next(entries, None)
    except PermissionError:
        raise PermissionError(errno.EACCES, "Permission denied: a folder this user cannot read", str(path)) from None


def walk_folders(root: str | os.PathLike) -> Iterator[tuple[Path, list[str]]]:
    """(folder, its file names) for ``root`` and every folder under it, symbolic links followed and
    cycles not. A folder this user cannot read is a :class:`PermissionError` naming it: skipped,
    a dataset would be read as less than it holds."""
    require_readable_folder(root)

    def unreadable(exc: OSError):
        raise PermissionError(exc.errno, f"{exc.strerror}: a folder of the dataset this user cannot read",
                              exc.filename) from None

    seen = set()  # (device, inode) of every folder walked
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True, onerror=unreadable):
        st = os.stat(dirpath)
        if (st.st_dev, st.st_ino) in seen:
            dirnames[:] = []
            continue
        seen.add((st.st_dev, st.st_ino))
        yield Path(dirpath), filenames
