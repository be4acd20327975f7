"""Atomic file writes (a temporary file in the target folder, then ``os.replace``) and the lock of
an output folder one run owns at a time."""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it onto ``path`` on success.

    If the body raises, the temporary file is removed and ``path`` is left as it
    was, so no reader ever sees a half-written file.
    """
    target = Path(path)
    if target.is_dir():  # named before any temporary file exists, so no temporary name is ever shown
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:  # a folder this user cannot write: name the file asked for, not a temporary one
        raise OSError(exc.errno, f"{exc.strerror}: the folder {target.parent} cannot be written",
                      str(target)) from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp makes the file 0600; a written file gets the usual 0666 less the umask
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, target)
    except IsADirectoryError:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(target)) from None
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if exc.errno is None or exc.filename not in (None, str(tmp_path), tmp_path):
            raise
        # a full disk or a failing device mid-write (no file name, or the temporary one): name the target
        raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from exc
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0)  # the only portable way to read it: set and restore at once
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


class FolderLock:
    """``folder/.lock``, held with an exclusive ``flock`` while a run owns ``folder``: a second run
    into the same folder raises ``error`` naming the folder and the owner's pid (written into the
    file; ``doing``: what the other run does, e.g. "another extraction is writing this store").
    The lock dies with its process, so a file left by a killed run, an empty one (a full disk
    before the pid was written) or one naming a live but unrelated pid is simply taken over.
    Re-entrant within a process: a run that holds the folder may take it again (``dbn3d train``
    holds its output while it trains, and the model's save takes it too)."""

    _held: dict[str, int] = {}  # lock paths this process holds, and how many times

    def __init__(self, folder: str | os.PathLike, *, error: type[Exception], doing: str):
        self.path = Path(folder) / ".lock"
        self.error, self.doing = error, doing
        self._fd: int | None = None
        self._key = os.path.abspath(self.path)

    def __enter__(self):
        import fcntl

        if self._key in FolderLock._held:
            FolderLock._held[self._key] += 1
            return self

        for _ in range(5):
            fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                try:
                    pid = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
                finally:
                    os.close(fd)
                raise self.error(f"{self.path.parent}: {self.doing} (pid {pid}); wait for it, or stop "
                                 "that process") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # its owner removed the file between our open and our lock: take the new one
                os.close(fd)
                continue
            self._fd = fd
            FolderLock._held[self._key] = 1
            try:  # the owner's pid, for the message of a second run; the flock is the lock itself
                os.ftruncate(fd, 0)
                os.write(fd, str(os.getpid()).encode())
            except OSError:
                pass  # a full disk: the lock holds all the same
            return self
        raise self.error(f"{self.path.parent}: cannot take the lock {self.path}")

    def __exit__(self, *exc):
        if self._fd is None:  # an inner hold of a lock an outer one owns
            FolderLock._held[self._key] -= 1
            return
        del FolderLock._held[self._key]
        self.path.unlink(missing_ok=True)
        os.close(self._fd)
        self._fd = None
