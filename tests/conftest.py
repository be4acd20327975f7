"""Shared fixtures: paths to the real test files copied into tests/data."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
PCL = DATA / "pcl"
WASHINGTON = DATA / "washington"
PCLREF = DATA / "pclref"
SCENES = DATA / "rgbd-scenes"


def pytest_sessionstart(session):
    """Compile the numba kernels into their cache on the second core while the first runs the tests
    (a fresh clone compiles for about a minute); a test that needs a kernel before it is cached
    compiles it itself, as it would without this."""
    import tempfile

    log = tempfile.TemporaryFile()
    session.config._precompile = log, subprocess.Popen(  # noqa: S603 - our own module
        [sys.executable, "-m", "dbn3d.precompile"], stdout=subprocess.DEVNULL, stderr=log)


def pytest_sessionfinish(session):
    """``python -m dbn3d.precompile`` is tested here: a failure of it fails the run."""
    log, job = getattr(session.config, "_precompile", (None, None))
    if job is None:
        return
    if job.poll() is None:
        job.kill()
        job.wait()
    elif job.returncode != 0:
        log.seek(0)
        sys.stderr.write("python -m dbn3d.precompile failed:\n" + log.read().decode(errors="replace")[-3000:])
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
    log.close()


@pytest.fixture
def data_dir() -> Path:
    return DATA


def classifier_file(folder: Path) -> Path:
    """The keypoint classifier's file of a saved model: the one its recognizer.json names."""
    import json

    return Path(folder) / json.loads((Path(folder) / "recognizer.json").read_text())["classifier_file"]


def header_value(path: Path, key: str) -> list[str]:
    """A header line's values, read straight from the file (the independent source)."""
    with open(path, "rb") as fh:
        for raw in fh:
            line = raw.decode("ascii", "replace").split()
            if line and line[0] == key:
                return line[1:]
            if line and line[0] == "DATA":
                break
    raise KeyError(key)


CATS = ["bowl", "calculator", "coffee_mug", "marker"]  # the small generated dataset's categories


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    """A small generated dataset: 4 categories, 2 instances, 3 videos of 4 frames (96 views)."""
    from dbn3d.datasets.synthetic import generate

    root = tmp_path_factory.mktemp("pipe") / "data"
    generate(root, categories=CATS, instances=2, frames=4, seed=1, workers=2, progress=False)
    return root


@pytest.fixture(scope="session")
def store(dataset, tmp_path_factory):
    """``dataset``'s feature store with the default settings (read only: copy it to change it)."""
    from dbn3d.store import extract

    return extract(dataset, tmp_path_factory.mktemp("store") / "s", progress=False)


@contextlib.contextmanager
def lock_held_by_another_process(folder: Path):
    """A live process holding ``folder/.lock`` as a dbn3d run does (flock, its pid in the file);
    yields its pid."""
    import subprocess
    import sys
    import time

    path = Path(folder) / ".lock"
    code = ("import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_CREAT | os.O_RDWR); "
            "fcntl.flock(fd, fcntl.LOCK_EX); os.write(fd, str(os.getpid()).encode()); time.sleep(120)")
    other = subprocess.Popen([sys.executable, "-c", code, str(path)])
    try:
        for _ in range(500):  # until it holds the lock
            if path.exists() and path.read_text().strip() == str(other.pid):
                break
            time.sleep(0.01)
        yield other.pid
    finally:
        other.kill()
        other.wait()


def _drop_permission_override() -> None:
    """Clear CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from this process's capabilities: root keeps
    its uid (so the files it made stay its own) but is held to their modes, as any other user is."""
    import ctypes
    import os

    class Header(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]

    class Data(ctypes.Structure):
        _fields_ = [("effective", ctypes.c_uint32), ("permitted", ctypes.c_uint32),
                    ("inheritable", ctypes.c_uint32)]

    libc = ctypes.CDLL(None, use_errno=True)
    header, data = Header(0x20080522, 0), (Data * 2)()  # _LINUX_CAPABILITY_VERSION_3: two 32-bit words
    if libc.capget(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capget failed")
    override = (1 << 1) | (1 << 2)  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH
    data[0].effective &= ~override
    data[0].permitted &= ~override
    if libc.capset(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capset failed")
    assert os.access("/", os.W_OK) == (os.stat("/").st_mode & 0o200 != 0)


def main_as_unprivileged_user(argv: list[str]) -> tuple[int, str]:
    """``dbn3d.cli.main(argv)`` in a forked child held to file modes as an ordinary user is: when
    the tests run as root (who reads and writes any folder whatever its mode), the child drops the
    capabilities that override them. Returns (exit code, stdout + stderr)."""
    import os

    from dbn3d.cli import main

    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        code = 3
        try:
            os.close(read)
            sys.stdout = sys.stderr = os.fdopen(write, "w", buffering=1)
            if os.geteuid() == 0:
                _drop_permission_override()
            code = main(argv)
            sys.stdout.flush()
        except BaseException as exc:  # noqa: BLE001 - reported to the parent, which fails the test
            print(f"child: {exc!r}", file=sys.stderr)
        finally:
            os._exit(code)
    os.close(write)
    chunks = []
    while chunk := os.read(read, 65536):
        chunks.append(chunk)
    os.close(read)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status), b"".join(chunks).decode()


# the pclref fixture records (after the paths above, which that module reads)
from pclref_cases import case  # noqa: E402, F401 - the `case` fixture of test_normals.py and test_shot.py
