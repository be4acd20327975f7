"""Default training time: ``Recognizer().fit`` on 1,000 real Washington views, on this machine.

    python benchmarks/bench_train.py [--root ../shared/data/washington-balls/rgbd-dataset] [--views 1000] \
        [--recognizer '{"classifier_grid": "auto"}']

The real balls (383 views) are cycled up to ``--views`` (describing is per view, training per
descriptor: the time is what 1,000 views of this size cost). Prints the time to describe the
views and to train the default Recognizer (fused: the regularised DBN on the keypoints'
descriptors, the fusion weight chosen on a held-out video, the view-level classifier), with
the training-set size. Labels: the instance; groups: the video (the lai-instance rule).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from dbn3d.datasets.washington import load_view, scan
from dbn3d.pipeline import Recognizer

DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "washington-balls" / "rgbd-dataset"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(DEFAULT_ROOT))
    ap.add_argument("--views", type=int, default=1000)
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--recognizer", type=json.loads, default={}, metavar="JSON",
                    help="Recognizer settings other than the defaults, e.g. '{\"classifier_grid\": \"auto\"}'")
    args = ap.parse_args()
    views = scan(args.root)
    views = [views[i % len(views)] for i in range(args.views)]
    t = time.perf_counter()
    clouds = [load_view(v) for v in views]
    t_read = time.perf_counter() - t
    rec = Recognizer(random_state=0, **args.recognizer)
    t = time.perf_counter()
    descs = rec._describe_all(clouds, progress=args.progress)
    t_describe = time.perf_counter() - t
    labels = np.array([v.instance for v in views])
    groups = np.array([str(v.video) for v in views])
    t = time.perf_counter()
    rec.fit_descriptors([d.descriptors for d in descs], labels, groups=groups, progress=args.progress,
                        global_descriptors=np.stack([d.global_descriptor for d in descs]))
    t_train = time.perf_counter() - t
    n_desc = sum(len(d.descriptors) for d in descs)
    print("| views | descriptors | read s | describe s | train s | total fit s (describe + train) |")
    print("|---|---|---|---|---|---|")
    print(f"| {len(views)} | {n_desc} | {t_read:.0f} | {t_describe:.0f} | {t_train:.0f} | {t_describe + t_train:.0f} |")
    print(f"fusion weight (local expert) chosen on the held-out video: {rec.fusion_weight_:.1f}; "
          f"DBN epochs: {len(rec.classifier_.history_)}, pre-training epochs per layer: "
          f"{rec.classifier_.pretrain_epochs}")


if __name__ == "__main__":
    main()
