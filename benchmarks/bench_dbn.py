"""RBM and DBN training against scikit-learn, with GFLOP/s: python benchmarks/bench_dbn.py"""

from dbn3d.bench import bench_dbn

if __name__ == "__main__":
    print(bench_dbn())
