"""Choose the Recognizer's default classifier by measurement, real data first.

Every candidate (a ``DBNClassifier`` preset with overrides, or a baseline of
``dbn3d.evaluate.make_model``) is trained and tested on each (store, protocol) through the
Recognizer, exactly as ``dbn3d evaluate`` does (5,000-descriptor budget, the protocol's own
validation groups for early stopping, seed 0). Prints a table of accuracies (%).

    python benchmarks/choose_default.py --store balls-shot=STORE [--store ...] \
        --protocol lai-instance lai-acf [--cross gen-cshot:gsh-cshot] [--candidates NAME=JSON ...]

A candidate is ``name=json``: {"base": "regularized" | "paper" | "nolearn", overrides...}; a
bare name is a model of ``make_model`` (``rbf-svm``, ``knn``, ...); ``default`` is the
Recognizer's own default classifier, ``default-grid`` the same with ``classifier_grid="auto"``
(input dropout 0 or 0.2 chosen on held-out training views: dbn3d.settings.DEFAULT_CLASSIFIER_GRID).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from dbn3d.learn import DBNClassifier
from dbn3d.learn.models import make_model  # baselines by name
from dbn3d.pipeline import Recognizer
from dbn3d.protocols import make_splits, validation_groups
from dbn3d.store import FeatureStore


def build(spec: str, seed: int):
    name, _, js = spec.partition("=")
    if name in ("default", "default-grid"):  # the Recognizer's default classifier (-grid: classifier_grid="auto")
        return name, lambda: name
    if not js:
        return name, lambda: make_model(name, seed=seed)
    kw = json.loads(js)
    base = kw.pop("base", "regularized")
    return name, lambda: getattr(DBNClassifier, base)(verbose=0, random_state=seed, **kw)


def inner_split(train_store, train_idx, task, protocol, seed):
    """Training views split again by the protocol's own rule: one validation group of each
    class (a video of each instance, an instance of each category), or 20 % of the views at
    random for the random-split protocols. Returns (inner train, validation) view indices."""
    rng = np.random.default_rng(seed + 1)
    labels = train_store.labels(task)[train_idx]
    groups = validation_groups(protocol, train_store.views, train_idx)
    held = np.zeros(len(train_idx), bool)
    for c in np.unique(labels):
        rows = np.flatnonzero(labels == c)
        if groups is None:
            held[rng.choice(rows, max(1, len(rows) // 5), replace=False)] = True
            continue
        names = np.unique(groups[rows])
        if len(names) >= 2:
            held[rows[groups[rows] == names[rng.integers(len(names))]]] = True
    return np.asarray(train_idx)[~held], np.asarray(train_idx)[held]


def run_predictions(train_store, train_idx, test_store, test_idx, task, protocol, factory, seed, budget,
                    fusion="local", local_part="auto", extra=None):
    """Train one candidate on the training views: (its labels for the test views, fit seconds,
    the chosen (settings, weight, keypoint part[, whole-view part]) or None)."""
    labels_train = train_store.labels(task)[train_idx]
    clf = factory()
    grid = "auto" if clf == "default-grid" else None
    clf = None if isinstance(clf, str) else clf
    rec = Recognizer(classifier=clf, max_descriptors=budget, random_state=seed, fusion=fusion, classifier_grid=grid,
                     local_part=local_part, **(extra or {}))
    groups = validation_groups(protocol, train_store.views, train_idx)
    whole = fusion != "local"
    t = time.perf_counter()
    rec.fit_descriptors(train_store.per_view(train_idx), labels_train, groups=groups,
                        global_descriptors=train_store.globals(train_idx) if whole else None)
    fit_s = time.perf_counter() - t
    chosen = getattr(rec, "selection_", {}).get("chosen")
    pred = rec.labels_from_proba(rec.proba_from_descriptors(test_store.per_view(test_idx),
                                                            test_store.globals(test_idx) if whole else None))
    parts = [] if chosen is None else [chosen.get(k) or "whole" for k in ("local_part", "global_part")
                                       if k == "local_part" or whole]
    return pred, fit_s, chosen and (chosen["params"], chosen["weight"], *parts)


def run(train_store, train_idx, test_store, test_idx, task, protocol, factory, seed, budget, fusion="local",
        local_part="auto", extra=None):
    pred, fit_s, chosen = run_predictions(train_store, train_idx, test_store, test_idx, task, protocol, factory,
                                          seed, budget, fusion, local_part, extra)
    return float(np.mean(pred == test_store.labels(task)[test_idx])), fit_s, chosen


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", action="append", default=[], metavar="NAME=PATH")
    ap.add_argument("--protocol", nargs="+", default=["lai-instance", "lai-acf"])
    ap.add_argument("--cross", action="append", default=[], metavar="TRAIN:TEST", help="cross-style store pair")
    ap.add_argument("--candidates", nargs="+", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=int, default=5000)
    ap.add_argument("--trials", type=int, default=3, help="trials of lai-acf and lai-category (default 3, as the demo)")
    ap.add_argument("--fusion", default="local", choices=["local", "global", "fused"],
                    help="the Recognizer's fusion (default local: the candidates are local classifiers)")
    ap.add_argument("--local-part", default="auto", choices=["auto", "whole", "shot"],
                    help="the Recognizer's local_part for every candidate (default auto, the Recognizer's default; "
                         "dbn3d evaluate gives it to the default model only, the others read whole descriptors)")
    ap.add_argument("--validation", action="store_true",
                    help="also score each candidate on a validation split of the training views (the choice)")
    ap.add_argument("--recognizer", type=json.loads, default={}, metavar="JSON",
                    help='further Recognizer settings for every candidate, e.g. \'{"proba_floor": 1e-12}\'')
    args = ap.parse_args()
    part = None if args.local_part == "whole" else args.local_part
    stores = {k: FeatureStore(v) for k, v in (s.split("=", 1) for s in args.store)}
    jobs = [(name, p) for name in stores for p in args.protocol]
    jobs += [(pair, "cross-style") for pair in args.cross]
    print(f"{'candidate':<22} {'data':<14} {'protocol':<13} {'test %':>10} {'fit s':>6}  chosen (settings, weight, parts)", flush=True)
    for spec in args.candidates:
        name, factory = build(spec, args.seed)
        for data, protocol in jobs:
            if protocol == "cross-style":
                a, b = data.split(":")
                tr, te = FeatureStore(a), FeatureStore(b)
                results = [run(tr, np.arange(len(tr)), te, np.arange(len(te)), "category", protocol, factory,
                               args.seed, args.budget, args.fusion, part, args.recognizer)]
            else:
                store = stores[data]
                results = [run(store, s.train, store, s.test, s.task, protocol, factory, args.seed, args.budget,
                               args.fusion, part, args.recognizer)
                           for s in make_splits(protocol, store.views, seed=args.seed, n_trials=args.trials)]
            acc = [r[0] for r in results]
            std = f" ± {100 * np.std(acc):.1f}" if len(acc) > 1 else ""
            val = ""
            if args.validation:
                if protocol == "cross-style":
                    splits = [(tr, np.arange(len(tr)))]
                else:
                    splits = [(store, s.train) for s in make_splits(protocol, store.views, seed=args.seed, n_trials=args.trials)]
                task = "category" if protocol == "cross-style" else make_splits(protocol, splits[0][0].views,
                                                                                 seed=args.seed)[0].task
                vals = []
                for st, train_idx in splits:
                    inner, held = inner_split(st, train_idx, task, protocol, args.seed)
                    vals.append(run(st, inner, st, held, task, protocol, factory, args.seed, args.budget,
                                    args.fusion, part, args.recognizer)[0])
                val = f"  validation {100 * np.mean(vals):.1f}"
            print(f"{name:<22} {data[-14:]:<14} {protocol:<13} {100 * np.mean(acc):>6.1f}{std:<7} "
                  f"{np.mean([r[1] for r in results]):>5.0f}  {[r[2] for r in results]}{val}", flush=True)


if __name__ == "__main__":
    main()
