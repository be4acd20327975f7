"""Run every benchmark and print their tables (``make bench``)."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

BENCHMARKS = ["bench_io"]

if __name__ == "__main__":
    for name in BENCHMARKS:
        importlib.import_module(name).main([])
        print()
