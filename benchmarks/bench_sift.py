"""SIFT keypoints against PCL at 1 and 2 threads: python benchmarks/bench_sift.py"""

from dbn3d.bench import bench_sift

if __name__ == "__main__":
    print(bench_sift())
