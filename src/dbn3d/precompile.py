"""Compile dbn3d's numba kernels ahead of their first use: ``python -m dbn3d.precompile``.

The kernels are compiled on first use and cached on disk (beside the sources, or in the folder
``NUMBA_CACHE_DIR`` names), so the first describe, scene or FPFH of a fresh install waits for the
compiler (about a minute on two cores), and every later process loads the cache in milliseconds.
This runs each kernel once on a small made-up input, with the argument types real inputs give,
so that the wait happens when the environment is built (a Docker image, a robot's setup step)
instead of at a robot's first frame::

    pip install dbn3d && python -m dbn3d.precompile --jobs 2

``--jobs N`` compiles the groups of kernels in N processes side by side.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def _object_cloud(seed: int = 0):
    """A coloured, bumpy 12 x 12 cm patch at 2 mm spacing (5,041 points): SIFT finds keypoints on it."""
    from .cloud import PointCloud

    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(-0.06, 0.06, 71), np.linspace(-0.06, 0.06, 71))
    z = 0.8 + 0.015 * np.sin(60 * u) * np.cos(45 * v) + rng.normal(0, 2e-4, u.shape)
    xyz = np.c_[u.ravel(), v.ravel(), z.ravel()].astype(np.float32)
    shade = (0.5 + 0.5 * np.sin(80 * u.ravel()) * np.cos(70 * v.ravel()))[:, None]
    rgb = (shade * np.array([200, 60, 40]) + (1 - shade) * np.array([30, 120, 210])).astype(np.uint8)
    return PointCloud(xyz, rgb=rgb)


def _features() -> None:
    """Normals, SIFT, SHOT / CSHOT, every whole-view descriptor, the searches and filters."""
    from .description import describe
    from .features import GLOBAL_DESCRIPTORS
    from .filters import radius_outlier_removal, statistical_outlier_removal

    cloud = _object_cloud()
    describe(cloud, descriptor="cshot", global_descriptor="colour-shape")
    for name in GLOBAL_DESCRIPTORS:
        describe(cloud, descriptor="shot", global_descriptor=name)
    radius_outlier_removal(cloud, 0.005, 2)
    statistical_outlier_removal(cloud, 8, 1.0)


def _fpfh() -> None:
    from .description import describe

    describe(_object_cloud(), descriptor="fpfh", support_radius=0.03)


def _scene_and_io() -> None:
    """The scene step on a made-up frame (a table with a box), LZF-compressed PCD files, RBM sampling."""
    from .io import read_cloud, write_cloud
    from .learn import RBM
    from .scene import frame_from_rgbd, segment_scene

    h, w = 120, 160
    v, u = np.mgrid[0:h, 0:w]
    depth = (1000.0 + 4.0 * (v - h / 2)).astype(np.uint16)  # a plane seen from above at an angle
    depth[40:80, 60:100] -= 60  # a box 6 cm tall
    colour = np.zeros((h, w, 3), np.uint8)
    colour[..., 1] = 140
    frame = frame_from_rgbd(depth, colour, intrinsics=(140.0, 140.0, w / 2, h / 2))
    try:
        segment_scene(frame)
    except Exception:  # noqa: BLE001 - a made-up frame; compiling is the point, not its objects
        pass
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "patch.pcd"
        write_cloud(path, _object_cloud(), data="binary_compressed")
        read_cloud(path)
    X = np.random.default_rng(0).random((64, 8)).astype(np.float32)
    RBM(4, epochs=1, random_state=0).fit(X)


GROUPS = {"features": _features, "fpfh": _fpfh, "scene and files": _scene_and_io}


def _run(name: str) -> tuple[str, float]:
    warnings.simplefilter("ignore")
    t = time.perf_counter()
    GROUPS[name]()
    return name, time.perf_counter() - t


def precompile(jobs: int = 1, progress: bool = True) -> dict[str, float]:
    """Compile (or load from the cache) every kernel; returns the seconds each group took."""
    out = {}
    if jobs <= 1:
        for name in GROUPS:
            out.update([_run(name)])
            if progress:
                print(f"{name}: {out[name]:.1f} s", file=sys.stderr)
        return out
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for name, seconds in pool.map(_run, GROUPS):
            out[name] = seconds
            if progress:
                print(f"{name}: {seconds:.1f} s", file=sys.stderr)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dbn3d.precompile", description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=1, help="processes compiling side by side (default 1)")
    args = parser.parse_args(argv)
    t = time.perf_counter()
    precompile(max(1, args.jobs))
    print(f"dbn3d kernels compiled and cached in {time.perf_counter() - t:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
