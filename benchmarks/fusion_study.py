"""The fused Recognizer's choice of weight, re-done outside it for each whole-view part alone and
with each expert calibrated: what a different rule would have scored on the test views.

For a cross-style pair (or each split of a protocol) the keypoint DBN (``fusion="local"``) and the
view-level logistic regression (all of colour-shape, its shape part, its colour part) are trained
on the inner training views, scored on the held-out group (the Recognizer's own
``holdout_split`` of the protocol's validation groups), and the weight is chosen by the
one-standard-error rule, as ``Recognizer._select`` does; then both experts are trained on every
training view and the test views are classified at that weight. ``cal``: each expert's
log-posteriors divided first by a temperature fitted on the held-out views (least negative
log-likelihood). ``joint``: the part and the weight chosen together, as the Recognizer does (its
choice of keypoint part aside). Prints (chosen weight, test accuracy[, temperatures]) per rule.

    python benchmarks/fusion_study.py --cross TRAIN_STORE:TEST_STORE [--proba-floor 1e-12] [--global-smoothing 0.1]
    python benchmarks/fusion_study.py --store STORE --protocol lai-category --trials 10
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.optimize import minimize_scalar

from dbn3d.learn import holdout_split
from dbn3d.pipeline import Recognizer, fuse_log_posteriors
from dbn3d.protocols import make_splits, validation_groups
from dbn3d.store import FeatureStore

WEIGHTS = np.linspace(0.0, 1.0, 11)
SMOOTHING = 0.0  # the whole view's smoothing in every product (--global-smoothing)


def fuse(log_l, log_g, w):
    return fuse_log_posteriors(log_l, log_g, w, SMOOTHING)
PARTS = (None, "shape", "colour")


def log_softmax(z):
    z = z - np.nanmax(z, axis=1, keepdims=True)
    return z - np.log(np.nansum(np.exp(z), axis=1, keepdims=True))


def temperature(log_p, y):
    ok = ~np.isnan(log_p).any(axis=1)
    nll = lambda t: -np.mean(log_softmax(log_p[ok] / t)[np.arange(ok.sum()), y[ok]])  # noqa: E731
    return minimize_scalar(nll, bounds=(0.05, 50.0), method="bounded").x


def experts(train, train_idx, test, test_idx, task, protocol, floor):
    """(classes, keypoint log-posteriors, {part: whole-view log-posteriors}) of the test views."""
    y = train.labels(task)[train_idx]
    rec = Recognizer(fusion="local", max_descriptors=5000, random_state=0, proba_floor=floor,
                     descriptor=train.features["descriptor"])
    rec.fit_descriptors(train.per_view(train_idx), y, groups=validation_groups(protocol, train.views, train_idx))
    test_views = test.per_view(test_idx)
    local = np.log(np.clip(rec.proba_from_descriptors(test_views, expert="local"), 1e-12, 1.0))
    whole = {}
    for part in PARTS:
        view = Recognizer(fusion="global", global_part=part, random_state=0)
        view.fit_descriptors([np.empty((0, 1))] * len(y), y, global_descriptors=train.globals(train_idx))
        assert np.array_equal(view.classes_, rec.classes_)
        whole[part] = np.log(np.clip(view.proba_from_descriptors(test_views, test.globals(test_idx)), 1e-12, 1.0))
    return rec.classes_, local, whole


def one_se_weight(log_l, log_g, y):
    acc = np.array([np.mean(fuse(log_l, log_g, w).argmax(1) == y) for w in WEIGHTS])
    se = np.sqrt(acc.max() * (1 - acc.max()) / len(y))
    return WEIGHTS[np.flatnonzero(acc >= acc.max() - se - 1e-12)[0]]


def joint_choice(val_l, val_g, y):
    """The Recognizer's joint rule over (part, weight): every candidate within one standard error
    of the best validation accuracy, then the smallest weight, the most accurate, the whole first."""
    cand = [(np.mean(fuse(val_l, val_g[p], w).argmax(1) == y), w, rank, p)
            for rank, p in enumerate(PARTS) for w in WEIGHTS]
    best = max(c[0] for c in cand)
    se = np.sqrt(best * (1 - best) / len(y))
    acc, w, _, part = min((c for c in cand if c[0] >= best - se - 1e-12), key=lambda c: (c[1], -c[0], c[2]))
    return part, w


def study(train, train_idx, test, test_idx, task, protocol, floor):
    train_idx = np.asarray(train_idx)
    y_train = train.labels(task)[train_idx]
    inner, held = holdout_split(y_train, validation_groups(protocol, train.views, train_idx),
                                rng=np.random.default_rng(0))
    classes, val_l, val_g = experts(train, train_idx[inner], train, train_idx[held], task, protocol, floor)
    y_val = np.searchsorted(classes, y_train[held])
    classes, test_l, test_g = experts(train, train_idx, test, test_idx, task, protocol, floor)
    y_test = np.searchsorted(classes, test.labels(task)[test_idx])
    out = {}
    part, w = joint_choice(val_l, val_g, y_val)
    out["raw joint"] = (part or "whole", float(w), round(100 * np.mean(fuse(test_l, test_g[part], w).argmax(1) == y_test), 1))
    tl = temperature(val_l, y_val)
    tg = {p: temperature(val_g[p], y_val) for p in PARTS}
    part, w = joint_choice(log_softmax(val_l / tl), {p: log_softmax(val_g[p] / tg[p]) for p in PARTS}, y_val)
    fused = fuse(log_softmax(test_l / tl), log_softmax(test_g[part] / tg[part]), w)
    out["cal joint"] = (part or "whole", float(w), round(100 * np.mean(fused.argmax(1) == y_test), 1))
    for part in PARTS:
        name = part or "whole"
        w = one_se_weight(val_l, val_g[part], y_val)
        out[f"raw {name}"] = (float(w), round(100 * np.mean(fuse(test_l, test_g[part], w).argmax(1) == y_test), 1))
        tl, tg = temperature(val_l, y_val), temperature(val_g[part], y_val)
        w = one_se_weight(log_softmax(val_l / tl), log_softmax(val_g[part] / tg), y_val)
        fused = fuse(log_softmax(test_l / tl), log_softmax(test_g[part] / tg), w)
        out[f"cal {name}"] = (float(w), round(100 * np.mean(fused.argmax(1) == y_test), 1), round(tl, 2), round(tg, 2))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cross", metavar="TRAIN:TEST")
    ap.add_argument("--store")
    ap.add_argument("--protocol", default="lai-category")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--proba-floor", type=float, default=1e-12)
    ap.add_argument("--global-smoothing", type=float, default=0.0,
                    help="the whole view's smoothing in every product (default 0, the plain product the study "
                         "was first measured with; the Recognizer's default is 0.1)")
    args = ap.parse_args()
    global SMOOTHING
    SMOOTHING = args.global_smoothing
    if args.cross:
        a, b = args.cross.split(":")
        train, test = FeatureStore(a), FeatureStore(b)
        print(study(train, np.arange(len(train)), test, np.arange(len(test)), "category", "cross-style",
                    args.proba_floor), flush=True)
        return
    store = FeatureStore(args.store)
    for split in make_splits(args.protocol, store.views, seed=0, n_trials=args.trials):
        print(study(store, split.train, store, split.test, split.task, args.protocol, args.proba_floor), flush=True)


if __name__ == "__main__":
    main()
