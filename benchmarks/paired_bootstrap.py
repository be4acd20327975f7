"""Is model A better than model B on a protocol? A paired bootstrap over test *groups*.

Views of one object are not independent tests: on leave-an-instance-out the unit that varies is
the instance (ten a trial in the generated data). Both models are trained and tested on the same
splits through the Recognizer (as ``choose_default.py`` does); the (trial, test group) blocks are
then resampled with replacement and the difference of view accuracies A - B recomputed.

    python benchmarks/paired_bootstrap.py --store STORE --protocol lai-category --a default --b knn \
        [--fusion-a fused] [--local-part-a auto|whole|shot] [--trials 10]

Candidates are written as in ``choose_default.py`` (``default``, a baseline name, or
``name={"json": ...}``). Prints both accuracies, the difference and its 95 % percentile interval.
"""

from __future__ import annotations

import argparse

import numpy as np
from choose_default import build, run_predictions

from dbn3d.evaluate import default_local_part
from dbn3d.learn.models import DEFAULT_MODEL
from dbn3d.protocols import make_splits
from dbn3d.store import FeatureStore


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", required=True)
    ap.add_argument("--protocol", default="lai-category")
    ap.add_argument("--a", default="default")
    ap.add_argument("--b", default="knn")
    ap.add_argument("--group", default="instance", help="the resampled unit: instance or video (default instance)")
    ap.add_argument("--resamples", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=int, default=5000)
    ap.add_argument("--trials", type=int, default=3, help="trials of the protocol (default 3, as the demo)")
    for side in ("a", "b"):
        ap.add_argument(f"--fusion-{side}", default="local", choices=["local", "global", "fused"],
                        help=f"the Recognizer's fusion for model {side.upper()} (default local: the keypoint "
                             "classifier alone; fused with --a default is the Recognizer's own default)")
        ap.add_argument(f"--local-part-{side}", default=None, choices=["auto", "whole", "shot"],
                        help=f"the keypoint columns model {side.upper()} reads (default: as dbn3d evaluate, auto "
                             "for the default model, whole for the others)")
    args = ap.parse_args()
    store = FeatureStore(args.store)
    names = store.labels("instance")
    if args.group == "video":
        names = np.array([f"{v.instance}_{v.video}" for v in store.views])
    blocks = []  # (views, right by A, right by B) per (trial, group)
    for s in make_splits(args.protocol, store.views, seed=args.seed, n_trials=args.trials):
        right = []
        sides = ((args.a, args.fusion_a, args.local_part_a), (args.b, args.fusion_b, args.local_part_b))
        for spec, fusion, part in sides:
            _, factory = build(spec, args.seed)
            if part is None:  # as dbn3d evaluate does unless told
                part = default_local_part(DEFAULT_MODEL if spec in ("default", "default-grid") else spec)
            part = None if part == "whole" else part
            pred, _, _ = run_predictions(store, s.train, store, s.test, s.task, args.protocol, factory, args.seed,
                                         args.budget, fusion=fusion, local_part=part)
            right.append(pred == store.labels(s.task)[s.test])
        for g in np.unique(names[s.test]):
            m = names[s.test] == g
            blocks.append((m.sum(), right[0][m].sum(), right[1][m].sum()))
    b = np.array(blocks, float)
    diff = 100 * (b[:, 1].sum() - b[:, 2].sum()) / b[:, 0].sum()
    rng = np.random.default_rng(args.seed)
    draws = b[rng.integers(len(b), size=(args.resamples, len(b)))]
    boot = 100 * (draws[..., 1].sum(1) - draws[..., 2].sum(1)) / draws[..., 0].sum(1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    print(f"{args.protocol}, {len(b)} test {args.group}s ({int(b[:, 0].sum())} views): "
          f"{args.a} {100 * b[:, 1].sum() / b[:, 0].sum():.1f} %, {args.b} {100 * b[:, 2].sum() / b[:, 0].sum():.1f} %; "
          f"difference {diff:+.1f}, 95 % interval {lo:+.1f} .. {hi:+.1f}, P(difference >= 0) {np.mean(boot >= 0):.3f}")


if __name__ == "__main__":
    main()
