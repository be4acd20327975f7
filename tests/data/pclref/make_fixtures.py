"""Regenerate the PCL reference fixtures of this folder with shared/tools/pclref (PCL 1.13).

Usage (from the project root, with pclref built, see the README):

    python tests/data/pclref/make_fixtures.py [--pclref ~/.cache/pclref/pclref] [--only fpfh]

Each fixture is an .npz of PCL's own CSV outputs (float32; rows sampled where the full output
is large); `meta` in each records the exact pclref command. Never needed by `make test`.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE.parent
ROOT = DATA.parent.parent


def csv(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.float64, ndmin=2)


def run(pclref: str, cloud: Path, args: list[str]) -> tuple[Path, list[str]]:
    out = Path(tempfile.mkdtemp(prefix="pclref-"))
    cmd = [pclref, str(cloud.relative_to(ROOT)), "-o", str(out), *args]
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    return out, ["pclref", *cmd[1:2], "-o", "OUT", *args]


def save(name: str, meta: dict, **arrays):
    arrays = {k: np.asarray(v, dtype=np.float32) if np.asarray(v).dtype.kind == "f" else np.asarray(v)
              for k, v in arrays.items()}
    np.savez_compressed(HERE / f"{name}.npz", meta=json.dumps(meta), **arrays)
    print(name, {k: v.shape for k, v in arrays.items()})


def descriptors(pclref, name, cloud, args, sample=None, seed=0):
    out, cmd = run(pclref, cloud, args)
    timings = json.loads((out / "timings.json").read_text())
    arrays = {"normals": csv(out / "normals.csv"), "keypoints": csv(out / "keypoints.csv")}
    rows = np.arange(len(arrays["keypoints"]))
    if sample is not None and sample < len(rows):
        rows = np.sort(np.random.default_rng(seed).choice(len(rows), sample, replace=False))
    arrays["rows"] = rows
    arrays["keypoints"] = arrays["keypoints"][rows]
    for part in ("lrf", "shot", "cshot"):
        arrays[part] = csv(out / f"{part}.csv")[rows]
    save(name, {"command": " ".join(cmd), "timings": timings}, **arrays)


def white_cloud() -> Path:
    """A curved patch of random colours, a tenth of them pure white (PCL's LUT overflow)."""
    import dbn3d

    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.05, 0.05, size=(3000, 2))
    xyz = np.c_[xy, 0.8 + 0.3 * (xy**2).sum(1)].astype(np.float32)
    rgb = rng.integers(0, 256, size=(3000, 3)).astype(np.uint8)
    rgb[:300] = 255
    rgb[300:400] = (254, 255, 255)
    path = HERE / "white_patch.pcd"
    dbn3d.write_cloud(path, dbn3d.PointCloud(xyz, rgb=rgb), data="binary")
    return path


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pclref", default=str(Path.home() / ".cache/pclref/pclref"))
    parser.add_argument("--only", choices=["fpfh"], default=None, help="regenerate only these fixtures")
    args = parser.parse_args()
    pclref = args.pclref
    if args.only == "fpfh":
        return fpfh_fixtures(pclref)
    pcl, wash = DATA / "pcl", DATA / "washington" / "rgbd-dataset_pcd_ascii"
    # 1. PCL's own unit-test configuration: bun0, radius 0.04, every point
    descriptors(pclref, "bun0_r0.04_all", pcl / "bun0.pcd",
                ["--normal-radius", "0.04", "--support-radius", "0.04", "--all-points"])
    # 2. milk_color, normal radius 0.01, support 0.02 / 0.05 on all points (300 rows kept) and on SIFT
    for r in ("0.02", "0.05"):
        descriptors(pclref, f"milk_color_r{r}_all", pcl / "milk_color.pcd",
                    ["--normal-radius", "0.01", "--support-radius", r, "--all-points", "--threads", "2"],
                    sample=300)
    descriptors(pclref, "milk_color_r0.05_sift", pcl / "milk_color.pcd",
                ["--normal-radius", "0.01", "--support-radius", "0.05", "--sift-min-scale", "0.005",
                 "--sift-octaves", "6", "--sift-scales", "4", "--sift-min-contrast", "0.005"])
    # 3. a Washington view (food bag, 16,953 points), support radius 0.03 for a small object
    descriptors(pclref, "food_bag_r0.03_sift", wash / "food_bag_1_1_1.pcd",
                ["--normal-radius", "0.01", "--support-radius", "0.03", "--sift-min-scale", "0.003",
                 "--sift-octaves", "4", "--sift-scales", "3", "--sift-min-contrast", "0.005"])
    # 4. pure white: PCL's out-of-bounds CIELab table read
    descriptors(pclref, "white_patch_r0.02_all", white_cloud(),
                ["--normal-radius", "0.01", "--support-radius", "0.02", "--all-points"], sample=400)
    # 4b. a small cluster (396 points) of the real RGB-D Scenes frame table_1_26 under simulated
    #     Kinect depth noise (noisy_cluster.pcd, committed as written): one SIFT keypoint's CSHOT is
    #     NaN in PCL (no neighbour contributes: the division by a zero norm)
    descriptors(pclref, "noisy_cluster_r0.05_sift", HERE / "noisy_cluster.pcd",
                ["--normal-radius", "0.01", "--support-radius", "0.05", "--sift-min-scale", "0.003",
                 "--sift-octaves", "4", "--sift-scales", "3", "--sift-min-contrast", "0.005"])
    # 5. SIFT keypoints alone (PCL's unit test on cturtle) and the voxel grid
    for name, cloud, args in [
        ("cturtle_sift", pcl / "cturtle.pcd", ["--sift-min-scale", "0.02", "--sift-octaves", "5",
                                               "--sift-scales", "3", "--sift-min-contrast", "0.03"]),
        ("calculator_sift", wash / "calculator_1_4_214.pcd", ["--sift-min-scale", "0.003", "--sift-octaves", "4",
                                                              "--sift-scales", "3", "--sift-min-contrast", "0.005"]),
    ]:
        out, cmd = run(pclref, cloud, [*args, "--keypoints-only"])
        save(name, {"command": " ".join(cmd), "timings": json.loads((out / "timings.json").read_text())},
             keypoints=csv(out / "keypoints.csv"))
    # 6. VFH (global) of the five Washington PCDs, normals over 1 cm: one 308-value row each
    vfhs, cmds = {}, {}
    for cloud in sorted(wash.glob("*.pcd")):
        out, cmd = run(pclref, cloud, ["--normal-radius", "0.01", "--vfh", "--keypoints-only"])
        vfhs[cloud.stem] = csv(out / "vfh.csv")[0]
        cmds[cloud.stem] = {"command": " ".join(cmd), "vfh_ms": json.loads((out / "timings.json").read_text())["vfh_ms"]}
    save("washington_vfh", cmds, **vfhs)
    for leaf in ("0.005", "0.01"):
        out, cmd = run(pclref, pcl / "milk_color.pcd", ["--voxel", leaf, "--keypoints-only", "--sift-min-scale", "0.01"])
        save(f"milk_color_voxel{leaf}", {"command": " ".join(cmd)}, points=csv(out / "points.csv"))
    fpfh_fixtures(pclref)


def fpfh_fixtures(pclref):
    """7. FPFH (FPFHEstimationOMP, 1 thread) at PCL's SIFT keypoints and at every point (sampled)."""
    pcl, wash = DATA / "pcl", DATA / "washington" / "rgbd-dataset_pcd_ascii"
    for name, cloud, args, sample in [
        ("fpfh_milk_color_r0.03_sift", pcl / "milk_color.pcd", ["--normal-radius", "0.01"], None),
        ("fpfh_milk_color_r0.02_all", pcl / "milk_color.pcd", ["--normal-radius", "0.01", "--all-points"], 400),
        ("fpfh_bun0_r0.06_all", pcl / "bun0.pcd", ["--normal-radius", "0.04", "--all-points"], None),
        ("fpfh_food_bag_r0.03_sift", wash / "food_bag_1_1_1.pcd", ["--normal-radius", "0.01"], None),
        ("fpfh_calculator_r0.03_sift", wash / "calculator_1_4_214.pcd", ["--normal-radius", "0.01"], None),
    ]:
        radius = name.split("_r")[1].split("_")[0]
        out, cmd = run(pclref, cloud, [*args, "--fpfh", radius, "--threads", "1"])
        kps, ref = csv(out / "keypoints.csv"), csv(out / "fpfh.csv")
        rows = np.arange(len(kps))
        if sample is not None:
            rows = np.sort(np.random.default_rng(0).choice(len(rows), sample, replace=False))
        save(name, {"command": " ".join(cmd), "radius": float(radius),
                    "fpfh_ms": json.loads((out / "timings.json").read_text())["fpfh_ms"]},
             normals=csv(out / "normals.csv")[:, :3], keypoints=kps[rows, :3], fpfh=ref[rows], rows=rows)


if __name__ == "__main__":
    main()
