"""Outlier exposure for the whole-view expert: do generated distractors teach it to doubt real
objects of other categories?

The shipped model's whole-view expert (StandardScaler + LogisticRegression on its whole-view
descriptor: sizes, D2 and, with ``shape-upright``, how the view stands) is refitted on a generated dataset's instances 1 and 2, with and without outlier
exposure (Hendrycks, Mazeika and Dietterich 2019): distractor views are generated views of
instances 1 and 2 made into no known thing (scaled 0.4-0.65x or 1.6-2.5x about their centroid,
or one axis stretched 0.3-0.5x or 2-3.5x), and each is added once per class with weight
``lam * n_views / (n_distractors * n_classes)``: the cross-entropy to the uniform posterior,
``lam`` times as heavy in all as the real labels. Reported per ``lam``:

* on generated instance 3 (never trained on): AUROC of the highest posterior, instance-3
  views against distractors made from them (the criterion one could choose ``lam`` by);
* on the real views of ``shared/data``: accuracy on the views of the 14 categories, and AUROC of
  the highest posterior, those named right against the real objects of other categories
  (``washington-other-categories``) and against the real balls.

Usage::

    dbn3d generate GEN --categories apple bowl calculator cell_phone coffee_mug tomato food_bag \\
        food_box marker notebook cap cereal_box soda_can flashlight --instances 3 --seed 0
    python benchmarks/outlier_exposure.py --generated GEN --work DIR
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import roc_auc_score
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from transfer import REAL_SETS, SHARED

import dbn3d
from dbn3d.datasets.washington import scan
from dbn3d.io.washington import load_view

LAMBDAS = (0.0, 0.03, 0.1, 0.3, 1.0, 3.0)


def _instance_number(instance: str) -> int:
    return int(instance.rsplit("_", 1)[1])


def _transformed(cloud, rng):
    """Three distractors of one view: smaller, larger, stretched along one axis."""
    xyz = cloud.xyz.astype(np.float64)
    centre = np.nanmean(xyz, axis=0)
    factors = [np.full(3, rng.uniform(0.4, 0.65)), np.full(3, rng.uniform(1.6, 2.5))]
    stretch = np.ones(3)
    stretch[rng.integers(3)] = rng.uniform(0.3, 0.5) if rng.random() < 0.5 else rng.uniform(2.0, 3.5)
    factors.append(stretch)
    return [dbn3d.PointCloud(((xyz - centre) * f + centre).astype(np.float32), rgb=cloud.rgb) for f in factors]


def _describe(model, views, cache: Path, distract_seed: int | None = None):
    """Whole-view descriptors (n, d), categories and instances of ``views`` (or of their
    distractors when ``distract_seed`` is given), cached in ``cache``."""
    if cache.exists():
        z = np.load(cache)
        return z["X"], z["y"], z["inst"]
    rng = np.random.default_rng(distract_seed)
    X, y, inst = [], [], []
    for v in views:
        cloud = load_view(v)
        for c in ([cloud] if distract_seed is None else _transformed(cloud, rng)):
            X.append(model.describe(c, local=False).global_descriptor)
            y.append(v.category)
            inst.append(v.instance)
    X, y, inst = np.array(X), np.array(y), np.array(inst)
    np.savez(cache, X=X, y=y, inst=inst)
    return X, y, inst


def _auroc(inliers, outliers) -> float:
    return float(roc_auc_score(np.r_[np.ones(len(inliers)), np.zeros(len(outliers))], np.r_[inliers, outliers]))


def exposed_fit(clf, X, y, distractors, classes, lam):
    """``clf`` (a pipeline ending in a classifier that takes sample weights) fitted on the labelled
    views and each distractor once per class, weighted ``lam * n_views / (n_distractors *
    n_classes)``: the cross-entropy to the uniform posterior, ``lam`` times as heavy as the labels."""
    w = np.ones(len(y))
    if lam > 0 and len(distractors):
        k, n = len(classes), len(distractors)
        X = np.vstack([X] + [distractors] * k)
        y = np.concatenate([y] + [np.full(n, c) for c in classes])
        w = np.concatenate([w, np.full(n * k, lam * len(w) / (n * k))])
    return clf.fit(X, y, **{f"{clf.steps[-1][0]}__sample_weight": w})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--generated", required=True, help="a dbn3d generate folder of the 14 categories, 3 instances")
    ap.add_argument("--work", required=True, help="cache of the descriptors")
    ap.add_argument("--shared", default=str(SHARED))
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    model = dbn3d.pretrained()
    known = sorted(map(str, model.classes_))
    gen_views = scan(args.generated, every=3, kinds=("pcd",))
    train_views = [v for v in gen_views if _instance_number(v.instance) != 3]
    held_views = [v for v in gen_views if _instance_number(v.instance) == 3]
    Xtr, ytr, _ = _describe(model, train_views, work / "train.npz")
    Xho, _, _ = _describe(model, held_views, work / "held.npz")
    D, _, _ = _describe(model, train_views, work / "distractors.npz", distract_seed=0)
    Dho, _, _ = _describe(model, held_views, work / "distractors-held.npz", distract_seed=1)
    real = {name: _describe(model, scan(Path(args.shared) / root, kinds=kinds), work / f"real-{name}.npz")
            for name, (root, kinds) in REAL_SETS.items()}
    mine = [(X[np.isin(y, known)], y[np.isin(y, known)]) for name, (X, y, _) in real.items() if name != "balls"]
    Xk, yk = np.vstack([m[0] for m in mine]), np.concatenate([m[1] for m in mine])
    others = real["others"][0][~np.isin(real["others"][1], known)]
    balls = real["balls"][0]
    print(f"generated: {len(Xtr)} training views, {len(D)} distractors; instance 3: {len(Xho)} views, "
          f"{len(Dho)} distractors. Real: {len(Xk)} views of the {len(known)} categories, {len(others)} "
          f"objects of others, {len(balls)} ball views")
    print("| lam | generated AUROC (instance 3 vs its distractors) | real accuracy | "
          "real AUROC vs other categories | real AUROC vs balls |")
    print("|---|---|---|---|---|")
    for lam in LAMBDAS:
        clf = exposed_fit(make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=5000)), Xtr, ytr, D,
                          known, lam)
        P = clf.predict_proba(Xk)
        right = clf.classes_[P.argmax(axis=1)] == yk
        conf = P.max(axis=1)[right]
        top = [clf.predict_proba(Z).max(axis=1) for Z in (Xho, Dho, others, balls)]
        print(f"| {lam} | {_auroc(top[0], top[1]):.3f} | {100 * right.mean():.1f} | {_auroc(conf, top[2]):.3f} | "
              f"{_auroc(conf, top[3]):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
