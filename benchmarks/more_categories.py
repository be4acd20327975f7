"""More generated categories for the whole-view expert: does teaching them name real objects of
them, and what does it cost the real views of the categories it knows?

The shipped model's whole-view expert (StandardScaler + LogisticRegression on its whole-view
descriptor) is refitted on generated views of its own categories, then of those and the
``--extra`` ones; its open-set threshold is the 5 % quantile of its highest posterior on the
calibration views. Reported for both, on the real views of ``shared/data`` and on the objects
`dbn3d scene` finds on the 5 RGB-D Scenes frames of ``tests/data/rgbd-scenes``: the real apple
crops (and what they are named), the sample, the real PCDs of other categories (each of the
extra ones listed), the balls, and the table's labelled objects and clutter. ``--colour`` adds
the mean and spread of the view's CIELab colour to the whole view.

Usage (the shipped build's settings; every category's views are the same in any selection)::

    dbn3d generate TRAIN --categories apple bowl calculator cell_phone coffee_mug tomato food_bag \\
        food_box marker notebook cap cereal_box soda_can flashlight orange lemon lime peach pear \\
        onion potato bell_pepper garlic --instances 3 --elevation 20 60 --seed 0
    dbn3d generate CAL --categories (the same) --instances 2 --elevation 20 60 --seed 1
    python benchmarks/more_categories.py --train TRAIN --calibration CAL --work W \\
        --extra orange lemon lime peach pear onion potato bell_pepper garlic [--colour]
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
from sklearn.base import clone
from transfer import REAL_SETS, SCENES, SHARED

import dbn3d
from dbn3d.datasets.scenes import scan_scenes
from dbn3d.datasets.washington import scan
from dbn3d.detection import match_detections
from dbn3d.features.whole import lab_histogram
from dbn3d.filters import turn_up
from dbn3d.io.washington import load_view
from dbn3d.scene import read_frame, recognize_scene

CLUTTER = "(clutter)"


def _whole(model, cloud) -> np.ndarray:
    """The model's whole-view descriptor of ``cloud`` and its mean and spread of CIELab colour."""
    return np.r_[model.describe(cloud, local=False).global_descriptor, lab_histogram(cloud)[144:]]


def _describe(model, views, cache: Path):
    if cache.exists():
        z = np.load(cache)
        return z["X"], z["y"]
    X = np.array([_whole(model, load_view(v)) for v in views])
    y = np.array([v.category for v in views])
    np.savez(cache, X=X, y=y)
    return X, y


def table_objects(model):
    """(cloud, truth, up, frame number) of each object ``dbn3d scene`` finds on the shared frames
    (truth: the matched box's category, or :data:`CLUTTER`)."""
    for number, record in enumerate(scan_scenes(SCENES)):
        frame = read_frame(record.rgb)
        objects = recognize_scene(frame, model).objects
        match = match_detections([o.image_box for o in objects], [o.n_points for o in objects],
                                 [b.as_tuple() for b in record.boxes], iou=0.5)
        for o, j in zip(objects, match, strict=True):
            yield frame.cloud.select(o.indices), CLUTTER if j < 0 else record.boxes[j].category, frame.up, number


def _table(model, cache: Path):
    """The whole views of the objects ``dbn3d scene`` finds on the shared frames, and their truth."""
    if cache.exists():
        z = np.load(cache)
        return z["X"], z["y"]
    rows = [(_whole(model, turn_up(cloud, up)), truth) for cloud, truth, up, _ in table_objects(model)]
    X, y = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    np.savez(cache, X=X, y=y)
    return X, y


def _report(clf, thr, real, table, extra) -> list[str]:
    lines = []
    for name, (X, truth) in real.items():
        P = clf.predict_proba(np.nan_to_num(X))
        label, conf = clf.classes_[P.argmax(axis=1)], P.max(axis=1)
        answer = np.where(conf >= thr, label, "unknown")
        known = np.isin(truth, clf.classes_)
        right = np.where(known, answer == truth, answer == "unknown")
        line = (f"  {name}: right {int(right.sum())} of {len(truth)} (closed set, known categories: "
                f"{int((label[known] == truth[known]).sum())} of {int(known.sum())})")
        if name in ("apples", "balls"):
            named, n = np.unique(answer, return_counts=True)
            line += "; answered " + ", ".join(f"{a} {k}" for a, k in zip(named, n, strict=True))
        lines.append(line)
        if name == "others":
            lines.append("    " + ", ".join(f"{t} -> {a} {p:.2f}" for t, a, p in zip(truth, label, conf, strict=True) if t in extra))
    X, truth = table
    P = clf.predict_proba(np.nan_to_num(X))
    label = clf.classes_[P.argmax(axis=1)]
    answer = np.where(P.max(axis=1) >= thr, label, "unknown")
    clutter = truth == CLUTTER
    lines.append(f"  table: labelled objects right {int((answer[~clutter] == truth[~clutter]).sum())} of "
                 f"{int((~clutter).sum())} (closed set {int((label[~clutter] == truth[~clutter]).sum())}), clutter "
                 f"unknown {int((answer[clutter] == 'unknown').sum())} of {int(clutter.sum())}")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", nargs="+", required=True, help="dbn3d generate folders of the training views")
    ap.add_argument("--calibration", nargs="+", required=True, help="folders of the calibration views")
    ap.add_argument("--extra", nargs="+", required=True, help="the categories to teach beside the model's")
    ap.add_argument("--work", required=True, help="cache of the descriptors")
    ap.add_argument("--colour", action="store_true", help="add the view's mean and spread of CIELab colour")
    ap.add_argument("--every", type=int, default=3, help="every N-th generated frame (the build's: 3)")
    ap.add_argument("--shared", default=str(SHARED))
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    model = dbn3d.pretrained()
    own = sorted(map(str, model.classes_))

    def views(folders, cats):
        return [v for f in folders for v in scan(f, every=args.every, kinds=("pcd",)) if v.category in cats]

    everything = own + list(args.extra)

    def cache(kind, folders):  # the cached descriptors of these folders, categories and frames only
        key = hashlib.sha256(json.dumps([[str(Path(f).resolve()) for f in folders], everything, args.every]).encode())
        return work / f"{kind}-{key.hexdigest()[:12]}.npz"

    Xtr, ytr = _describe(model, views(args.train, everything), cache("train", args.train))
    Xca, yca = _describe(model, views(args.calibration, everything), cache("calibration", args.calibration))
    real = {name: _describe(model, scan(Path(args.shared) / root, kinds=kinds), work / f"real-{name}.npz")
            for name, (root, kinds) in REAL_SETS.items()}
    table = _table(model, work / "table.npz")
    width = Xtr.shape[1] if args.colour else Xtr.shape[1] - 6
    for name, taught in (("its own categories", own), ("with the extra ones", everything)):
        tr, ca = np.isin(ytr, taught), np.isin(yca, taught)
        clf = clone(model.global_classifier_).fit(np.nan_to_num(Xtr[tr, :width]), ytr[tr])
        P = clf.predict_proba(np.nan_to_num(Xca[ca, :width]))
        thr = float(np.quantile(P.max(axis=1), 0.05))
        accuracy = float(np.mean(clf.classes_[P.argmax(axis=1)] == yca[ca]))
        print(f"{name} ({len(taught)}; {int(tr.sum())} training views): calibration views right {100 * accuracy:.1f} %, "
              f"threshold {thr:.3f}")
        shown = {k: (X[:, :width], y) for k, (X, y) in real.items()}
        print("\n".join(_report(clf, thr, shown, (table[0][:, :width], table[1]), set(args.extra))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
