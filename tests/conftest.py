"""Shared fixtures: paths to the real test files copied into tests/data."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
PCL = DATA / "pcl"
WASHINGTON = DATA / "washington"
PCLREF = DATA / "pclref"
SCENES = DATA / "rgbd-scenes"


@pytest.fixture
def data_dir() -> Path:
    return DATA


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


# the pclref fixture records (after the paths above, which that module reads)
from pclref_cases import case  # noqa: E402, F401 - the `case` fixture of test_normals.py and test_shot.py
