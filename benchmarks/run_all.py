"""Run every benchmark and print their tables (``make bench``)."""

from dbn3d.bench import BENCHMARKS

if __name__ == "__main__":
    for fn in BENCHMARKS.values():
        print(fn())
        print()
