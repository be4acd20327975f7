"""The scene step on the real RGB-D Scenes frames, per stage: python benchmarks/bench_scene.py [MODEL]"""

import sys

from dbn3d.bench import bench_scene

if __name__ == "__main__":
    print(bench_scene(model=sys.argv[1] if len(sys.argv) > 1 else None))
