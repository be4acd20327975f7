"""``dbn3d demo``: the main job on the embedded default data, ending in a report."""

from __future__ import annotations

from pathlib import Path

from .io import read_cloud, write_cloud

_SAMPLE = Path(__file__).resolve().parents[2] / "tests" / "data" / "washington"


def run_demo(out: Path) -> int:
    """Run what exists of the pipeline on the bundled Washington sample and report it."""
    from .datasets.washington import load_view, scan

    out.mkdir(parents=True, exist_ok=True)
    if not _SAMPLE.is_dir():
        print("dbn3d demo: the bundled sample (tests/data/washington) is not present in this install;"
              " run it from a source checkout (make demo).")
        return 0
    views = scan(_SAMPLE)
    lines = ["# dbn3d demo report", "", f"Washington sample: {len(views)} views", "",
             "| view | release | points | colour | extent x y z (m) |", "|---|---|---|---|---|"]
    for view in views:
        cloud = load_view(view)
        lo, hi = cloud.bounds()
        ext = " ".join(f"{v:.3f}" for v in hi - lo)
        lines.append(f"| {view.name} | {view.kind} | {len(cloud)} | {'yes' if cloud.has_color else 'no'} | {ext} |")
        if view.kind != "pcd":
            target = out / "clouds" / f"{view.name}_{view.kind}.pcd"
            write_cloud(target, cloud, data="binary_compressed")
            assert len(read_cloud(target)) == len(cloud)
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"\nread {len(views)} real views, wrote their clouds to {out / 'clouds'} and the report to {report}")
    return 0
