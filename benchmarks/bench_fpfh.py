"""FPFH against PCL's FPFHEstimationOMP at equal threads (and Open3D's): python benchmarks/bench_fpfh.py"""

from dbn3d.bench import bench_fpfh

if __name__ == "__main__":
    print(bench_fpfh())
