"""Normals against PCL's NormalEstimationOMP and Open3D's estimate_normals: python benchmarks/bench_normals.py"""

from dbn3d.bench import bench_normals

if __name__ == "__main__":
    print(bench_normals())
