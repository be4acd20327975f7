"""A table's own clutter as outliers: does the whole-view expert, taught the clutter of other frames
of the same table as no known thing, call a new frame's clutter ``unknown``?

For each of the 5 RGB-D Scenes frames of ``tests/data/rgbd-scenes`` (one left out at a time), the
shipped model's whole-view expert (its scaler and logistic regression, ``shape-upright``) is
refitted on its 1,008 generated training views and the other four frames' clutter detections
(``dbn3d scene``'s objects matched to no labelled box), each outlier added once per class with
weight ``lam * n_views / (n_outliers * n_classes)``: the cross-entropy to the uniform posterior
(outlier exposure, Hendrycks, Mazeika and Dietterich 2019), ``lam`` times as heavy in all as the
labels. Its threshold: the 5 % quantile of its highest posterior on the calibration views. The
left-out frame's objects are answered by ``dbn3d.openset.decide`` (the threshold, the size and
the proportions tests, the shipped margins). Reported per ``lam``: labelled objects named right
and clutter detections ``unknown``, summed over the 5 frames; and, for the expert taught all 18
clutter detections, what it answers on the real views of ``shared/data`` (the same rule): views of
its 14 categories named right, views of other categories ``unknown``.

Usage (TRAIN, CAL: the shipped build's training and calibration folders, ``dbn3d generate`` as
``python -m dbn3d.pretrained_model --build --work W`` writes them in ``W/data`` and ``W/calibration``)::

    python benchmarks/clutter_exposure.py --train TRAIN --calibration CAL --work DIR
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from more_categories import CLUTTER, table_objects
from outlier_exposure import exposed_fit
from sklearn.base import clone
from transfer import REAL_SETS, SHARED

import dbn3d
from dbn3d.datasets.washington import scan
from dbn3d.features.whole import veil_free_silhouette
from dbn3d.filters import turn_up
from dbn3d.io.washington import load_view
from dbn3d.openset import decide

LAMBDAS = (0.0, 0.03, 0.1, 0.3, 1.0, 3.0)


def _generated(model, folder, cache: Path):
    """Whole-view descriptors and categories of a generated folder's views (every 3rd frame)."""
    if cache.exists():
        z = np.load(cache)
        return z["X"], z["y"]
    views = [v for v in scan(folder, every=3, kinds=("pcd",)) if v.category in model.classes_]
    X = np.array([model.describe(load_view(v), local=False).global_descriptor for v in views])
    y = np.array([v.category for v in views])
    np.savez(cache, X=X, y=y)
    return X, y


def _real(model, cache: Path):
    """Whole view, silhouette, category and set name of every real view of ``shared/data``."""
    if cache.exists():
        z = np.load(cache)
        return z["G"], z["S"], z["y"], z["set"]
    views = [(name, v) for name, (root, kinds) in REAL_SETS.items() for v in scan(SHARED / root, kinds=kinds)]
    clouds = [load_view(v) for _, v in views]
    arrays = dict(G=np.array([model.describe(c, local=False).global_descriptor for c in clouds]),
                  S=np.array([veil_free_silhouette(c) for c in clouds]),
                  y=np.array([v.category for _, v in views]), set=np.array([name for name, _ in views]))
    np.savez(cache, **arrays)
    return arrays["G"], arrays["S"], arrays["y"], arrays["set"]


def _table(model, cache: Path):
    """Frame number, truth, whole view and silhouette of every object ``dbn3d scene`` finds."""
    if cache.exists():
        z = np.load(cache)
        return z["frame"], z["truth"], z["G"], z["S"]
    rows = []
    for cloud, truth, up, number in table_objects(model):
        view = turn_up(cloud, up)
        rows.append((number, truth, model.describe(view, local=False).global_descriptor, veil_free_silhouette(view)))
    arrays = dict(frame=np.array([r[0] for r in rows]), truth=np.array([r[1] for r in rows]),
                  G=np.array([r[2] for r in rows]), S=np.array([r[3] for r in rows]))
    np.savez(cache, **arrays)
    return arrays["frame"], arrays["truth"], arrays["G"], arrays["S"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", required=True, help="the shipped build's training views (dbn3d generate folder)")
    ap.add_argument("--calibration", required=True, help="its calibration views")
    ap.add_argument("--work", required=True, help="cache of the descriptors")
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    model = dbn3d.pretrained()
    classes = np.asarray(model.classes_)
    Xtr, ytr = _generated(model, args.train, work / "train.npz")
    Xca, _ = _generated(model, args.calibration, work / "calibration.npz")
    frame, truth, G, S = _table(model, work / "table.npz")
    Gr, Sr, yr, sets = _real(model, work / "real.npz")
    known = np.isin(yr, classes)
    balls, other = ~known & (sets == "balls"), ~known & (sets != "balls")
    Xtr, Xca, G0 = np.nan_to_num(Xtr), np.nan_to_num(Xca), np.nan_to_num(G)
    clutter = truth == CLUTTER
    print(f"{len(truth)} detections on {frame.max() + 1} frames: {int((~clutter).sum())} labelled objects, "
          f"{int(clutter.sum())} clutter")
    for lam in LAMBDAS:
        right = unknown = 0
        for f in np.unique(frame):
            clf = exposed_fit(clone(model.global_classifier_), Xtr, ytr, G0[(frame != f) & clutter], classes, lam)
            assert list(clf.classes_) == list(classes)
            threshold = float(np.quantile(clf.predict_proba(Xca).max(axis=1), 0.05))
            test = frame == f
            labels, _ = decide(model, clf.predict_proba(G0[test]), min_confidence=threshold,
                               global_descriptors=G[test], view_silhouettes=S[test])
            right += int((labels[~clutter[test]] == truth[test][~clutter[test]]).sum())
            unknown += int((labels[clutter[test]] == "unknown").sum())
        clf = exposed_fit(clone(model.global_classifier_), Xtr, ytr, G0[clutter], classes, lam)
        threshold = float(np.quantile(clf.predict_proba(Xca).max(axis=1), 0.05))
        labels, _ = decide(model, clf.predict_proba(np.nan_to_num(Gr)), min_confidence=threshold,
                           global_descriptors=Gr, view_silhouettes=Sr)
        print(f"lam {lam:g}: labelled objects right {right} of {int((~clutter).sum())}, clutter unknown "
              f"{unknown} of {int(clutter.sum())}; taught all {int(clutter.sum())}: threshold {threshold:.3f}, real "
              f"views of its categories right {int((labels[known] == yr[known]).sum())} of {int(known.sum())}, of "
              f"other objects unknown {int((labels[other] == 'unknown').sum())} of {int(other.sum())}, ball views "
              f"{int((labels[balls] == 'unknown').sum())} of {int(balls.sum())}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
