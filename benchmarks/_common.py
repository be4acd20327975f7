"""Helpers shared by the benchmarks: locating and running PCL's reference tool, timing."""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"


def pclref_binary() -> str | None:
    """The pclref executable: $DBN3D_PCLREF, ~/.cache/pclref/pclref, or pclref on PATH."""
    for candidate in (os.environ.get("DBN3D_PCLREF"), str(Path.home() / ".cache/pclref/pclref"),
                      shutil.which("pclref")):
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


def run_pclref(cloud: Path, *args: str) -> dict:
    """Run pclref once on ``cloud`` and return its timings.json."""
    binary = pclref_binary()
    if binary is None:
        raise RuntimeError("pclref not built: see shared/tools/pclref/README.md")
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([binary, str(cloud), "-o", out, *args], check=True, capture_output=True)
        return json.loads((Path(out) / "timings.json").read_text())


def median_time(fn, repeats: int = 7, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def table(rows: list[dict], columns: list[str]) -> str:
    """A Markdown table."""
    head = "| " + " | ".join(columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(str(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join([head, sep, *body])
