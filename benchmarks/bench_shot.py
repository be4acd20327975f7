"""SHOT / CSHOT against PCL at 1 and 2 threads: python benchmarks/bench_shot.py [--repeats 3]"""

import argparse

from dbn3d.bench import bench_shot

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    print(bench_shot(repeats=parser.parse_args().repeats))
