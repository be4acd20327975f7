"""End-to-end prediction latency against PCL's feature extraction: python benchmarks/bench_predict.py"""

from dbn3d.bench import bench_predict

if __name__ == "__main__":
    print(bench_predict())
