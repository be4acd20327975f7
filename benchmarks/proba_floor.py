"""Accuracy of the keypoint classifier for each ``proba_floor`` of the mean log-posterior.

One fit of the default local Recognizer (``fusion="local"``, the default DBN, 5,000-descriptor
budget, seed 0, the protocol's own validation groups) per split; the test views are then
classified with each floor (the floor changes no weight, only how the keypoints' posteriors are
combined). Accuracy % over all test views (a view without descriptors counts as wrong), trial
protocols mean ± std.

    python benchmarks/proba_floor.py --store balls-shot=STORE --protocol lai-instance lai-acf \
        [--trials 3] [--floors 1e-12 1e-8 1e-6 1e-4 1e-3 1e-2]
"""

from __future__ import annotations

import argparse

import numpy as np

from dbn3d.pipeline import Recognizer
from dbn3d.protocols import make_splits, validation_groups
from dbn3d.store import FeatureStore


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", action="append", required=True, metavar="NAME=PATH")
    ap.add_argument("--protocol", nargs="+", default=["lai-instance", "lai-acf"])
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--floors", type=float, nargs="+", default=[1e-12, 1e-8, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2])
    ap.add_argument("--budget", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"{'data':<16} {'protocol':<13} " + " ".join(f"{f:>11g}" for f in args.floors), flush=True)
    for name, path in (s.split("=", 1) for s in args.store):
        store = FeatureStore(path)
        for protocol in args.protocol:
            acc = {f: [] for f in args.floors}
            for split in make_splits(protocol, store.views, seed=args.seed, n_trials=args.trials):
                truth = store.labels(split.task)
                rec = Recognizer(fusion="local", max_descriptors=args.budget, random_state=args.seed,
                                 descriptor=store.features["descriptor"])
                rec.fit_descriptors(store.per_view(split.train), truth[split.train],
                                    groups=validation_groups(protocol, store.views, split.train))
                test = store.per_view(split.test)
                for f in args.floors:
                    rec.proba_floor = f
                    pred = rec.labels_from_proba(rec.proba_from_descriptors(test))
                    acc[f].append(float(np.mean(pred == truth[split.test])))
            cells = [f"{100 * np.mean(a):5.1f}" + (f" ± {100 * np.std(a):3.1f}" if len(a) > 1 else " " * 6)
                     for a in acc.values()]
            print(f"{name[-16:]:<16} {protocol:<13} " + " ".join(f"{c:>11}" for c in cells), flush=True)


if __name__ == "__main__":
    main()
