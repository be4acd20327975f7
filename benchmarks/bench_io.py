"""read_cloud against PCL's loadPCDFile, same files, same run: python benchmarks/bench_io.py"""

from dbn3d.bench import bench_io

if __name__ == "__main__":
    print(bench_io())
