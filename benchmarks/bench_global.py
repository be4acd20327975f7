"""Whole-view descriptors beside the local pipeline, and VFH against PCL: python benchmarks/bench_global.py"""

from dbn3d.bench import bench_global

if __name__ == "__main__":
    print(bench_global())
