"""read_cloud against PCL's loadPCDFile (pclref's load_ms), same files, same run.

Usage: python benchmarks/bench_io.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics

from _common import DATA, median_time, pclref_binary, run_pclref, table

from dbn3d import read_cloud

FILES = [
    ("milk_cartoon_all_small_clorox.pcd (640x480, binary_compressed)", DATA / "pcl" / "milk_cartoon_all_small_clorox.pcd"),
    ("food_bag_1_1_1.pcd (16,953 pts, ascii, Washington)", DATA / "washington" / "rgbd-dataset_pcd_ascii" / "food_bag_1_1_1.pcd"),
    ("notebook_1_1_1.pcd (13,941 pts, ascii, Washington)", DATA / "washington" / "rgbd-dataset_pcd_ascii" / "notebook_1_1_1.pcd"),
    ("cturtle.pcd (167,198 pts, binary_compressed)", DATA / "pcl" / "cturtle.pcd"),
]


def main(argv=None) -> str:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    have_pcl = pclref_binary() is not None
    rows = []
    for label, path in FILES:
        ours = median_time(lambda p=path: read_cloud(p), repeats=args.repeats)
        row = {"file": label, "dbn3d ms": f"{ours:.1f}"}
        if have_pcl:
            # pclref reports loadPCDFile + fromPCLPointCloud2 (what a PCL user pays to get a cloud)
            pcl = statistics.median(run_pclref(path, "--keypoints-only", "--sift-min-scale", "1")["load_ms"]
                                    for _ in range(args.repeats))
            row.update({"PCL ms": f"{pcl:.1f}", "dbn3d / PCL": f"{ours / pcl:.2f}"})
        rows.append(row)
    cols = ["file", "dbn3d ms", "PCL ms", "dbn3d / PCL"] if have_pcl else ["file", "dbn3d ms"]
    text = "### read_cloud vs PCL loadPCDFile (median of %d runs)\n\n" % args.repeats + table(rows, cols)
    if not have_pcl:
        text += "\n\n(pclref not built: PCL columns skipped)"
    print(text)
    return text


if __name__ == "__main__":
    main()
