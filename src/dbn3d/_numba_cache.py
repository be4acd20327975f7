"""Where numba keeps the compiled kernels (``cache=True``): beside the sources, else in the user's
cache folder, else, when neither can be written (an installation owned by another user and a
HOME that cannot be written: a container's ``--user``, ``nobody``), a private folder under the
system's temporary directory, so that no import fails with numba's "no locator available"."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path


def _writable(folder: Path) -> bool:
    """Whether files can be created in ``folder`` (made if missing): tried, not guessed, since
    permission bits say nothing about read-only mounts."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
        return True
    except OSError:
        return False


def _user_cache_folder() -> Path:
    """numba's user-wide cache folder on this platform (its ``_UserWideCacheLocator``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "numba"


def fallback_cache_dir(package_dir: Path, environ=os.environ) -> Path | None:
    """The folder to give numba as ``NUMBA_CACHE_DIR``, or None when numba's own choices work
    (or the user chose one)."""
    if environ.get("NUMBA_CACHE_DIR"):
        return None
    if _writable(package_dir / "__pycache__") or _writable(_user_cache_folder()):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
    return Path(tempfile.gettempdir()) / f"dbn3d-numba-cache-{uid}"


def configure(package_dir: Path) -> None:
    """Point numba at :func:`fallback_cache_dir` when its own locators cannot write."""
    folder = fallback_cache_dir(package_dir)
    if folder is None:
        return
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
    except OSError:
        return  # nowhere to write at all: numba's own error names the kernel
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    numba = sys.modules.get("numba")
    if numba is not None:  # imported before dbn3d: its configuration was read already
        numba.config.CACHE_DIR = str(folder)
