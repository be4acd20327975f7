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
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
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
    """``folder/.lock`` holding this process's id while a run owns ``folder``: a second run into
    the same folder raises ``error`` naming the folder and the pid (``doing``: what the other run
    does, e.g. "another extraction is writing this store"). A lock left by a killed run (its pid
    gone) is taken over."""

    def __init__(self, folder: str | os.PathLike, *, error: type[Exception], doing: str):
        self.path = Path(folder) / ".lock"
        self.error, self.doing = error, doing

    def __enter__(self):
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
                os.write(fd, str(os.getpid()).encode())
                os.close(fd)
                return self
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                    os.kill(pid, 0)
                except (ValueError, ProcessLookupError, FileNotFoundError):
                    self.path.unlink(missing_ok=True)  # a stale lock of a killed run
                    continue
                except PermissionError:
                    pass
                raise self.error(f"{self.path.parent}: {self.doing} (pid {pid}); wait for it, or remove "
                                 f"{self.path.name} if it is gone") from None
        raise self.error(f"{self.path.parent}: cannot take the lock {self.path}")

    def __exit__(self, *exc):
        self.path.unlink(missing_ok=True)
