"""Silhouettes without shadow points: would an aspect range or an upper size bound in the open-set rule
reject what the shipped model does not know, once the veil of mixed pixels is off the real views?

Every view's whole-view descriptor is computed as it is and without its shadow points
(:func:`dbn3d.filters.remove_shadow_points`, normals r = 1 cm, ``--max-angle``): the generated training
and calibration views of the shipped build, the real views of ``shared/data`` and the objects `dbn3d
scene` finds on the 5 RGB-D Scenes frames. The shipped model answers from the descriptor as it is (its
posteriors, threshold and size test: :func:`dbn3d.openset.decide`); then each test is added on the view's
silhouette without shadow points (its two largest 2-98 % extents):

* ``aspect``: the ratio of the two outside its predicted class's range over the training views;
* ``upper``: either larger than the class's largest training view;

by more than a margin, the ``--quantile`` point of how far the calibration views fall outside (at
least 1.25). Reported: the real views of the model's categories named right, the real objects of other
categories and the ball views `unknown`, and the table's labelled objects right and clutter `unknown`.

Usage (BUILD: the folder of ``python -m dbn3d.pretrained_model --build --work BUILD``, with its
``data`` and ``calibration`` views)::

    python benchmarks/shadow_points.py --build BUILD --work W [--max-angle 70] [--quantile 0.95]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from more_categories import CLUTTER, table_objects
from transfer import REAL_SETS, SHARED

import dbn3d
from dbn3d.datasets.washington import scan
from dbn3d.filters import remove_shadow_points, turn_up
from dbn3d.io.washington import load_view
from dbn3d.normals import estimate_normals
from dbn3d.openset import MIN_SIZE_MARGIN, decide


def _both(model, cloud, max_angle, up=None):
    """The whole-view descriptor of ``cloud`` as it is and without its shadow points (camera at the origin)."""
    cloud = cloud.select(cloud.finite_mask())
    kept = remove_shadow_points(cloud, estimate_normals(cloud, 0.01)[0], max_angle=max_angle)
    return [model.describe(turn_up(c, up), local=False).global_descriptor for c in (cloud, kept)]


def _describe(model, clouds_and_labels, cache: Path, max_angle):
    if cache.exists():
        z = np.load(cache)
        return z["raw"], z["kept"], z["y"]
    rows = [(*_both(model, c, max_angle, up), y) for c, y, up in clouds_and_labels]
    raw, kept, y = (np.array([r[i] for r in rows]) for i in range(3))
    np.savez(cache, raw=raw, kept=kept, y=y)
    return raw, kept, y


def _silhouette(G):
    e = np.sort(G[:, 3:6], axis=1)[:, ::-1]
    return e[:, :2]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", required=True, help="the shipped build's work folder (data/, calibration/)")
    ap.add_argument("--work", required=True, help="cache of the descriptors")
    ap.add_argument("--max-angle", type=float, default=70.0, help="degrees (default 70)")
    ap.add_argument("--quantile", type=float, default=0.95, help="of the calibration views (default 0.95)")
    ap.add_argument("--shared", default=str(SHARED))
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    model = dbn3d.pretrained()
    tag = f"{args.max_angle:g}"

    def views(root, **kw):
        return [(load_view(v), v.category, None) for v in scan(root, **kw)]

    sets = {name: _describe(model, views(Path(args.build) / folder, every=3, kinds=("pcd",)),
                            work / f"{name}-{tag}.npz", args.max_angle)
            for name, folder in (("train", "data"), ("calibration", "calibration"))}
    for name, (root, kinds) in REAL_SETS.items():
        sets[name] = _describe(model, views(Path(args.shared) / root, kinds=kinds), work / f"{name}-{tag}.npz",
                               args.max_angle)
    sets["table"] = _describe(model, ((c, t, up) for c, t, up, _ in table_objects(model)), work / f"table-{tag}.npz", args.max_angle)

    def proba(G):
        return model.proba_from_descriptors([np.empty((0, 1344), np.float32)] * len(G), np.nan_to_num(G))

    raw, _, y = sets["train"]
    S = _silhouette(raw)  # the generated views carry no veil: their silhouettes as they are
    ratio = S[:, 0] / S[:, 1]
    classes = list(model.classes_)
    largest = np.array([S[y == c].max(axis=0) for c in classes])
    aspect = np.array([[ratio[y == c].min(), ratio[y == c].max()] for c in classes])

    def outside(G_kept, labels):
        s = _silhouette(G_kept)
        k = np.array([classes.index(str(c)) for c in labels])
        a = s[:, 0] / s[:, 1]
        return {"upper": (s / largest[k]).max(axis=1),
                "aspect": np.maximum(a / aspect[k, 1], aspect[k, 0] / a)}

    raw, kept, _ = sets["calibration"]
    found = outside(kept, model.classes_[proba(raw).argmax(axis=1)])
    margin = {t: max(MIN_SIZE_MARGIN, float(np.quantile(v, args.quantile))) for t, v in found.items()}
    print(f"shadow points beyond {args.max_angle:g} degrees; margins at the {args.quantile:g} point of the "
          f"calibration views: " + ", ".join(f"{t} {m:.3f}" for t, m in margin.items()))
    print("| tests | real views of its categories right | other categories unknown | balls unknown | "
          "table objects right | table clutter unknown |")
    print("|---|---|---|---|---|---|")
    for tests in ((), ("aspect",), ("upper",), ("aspect", "upper")):
        cells = {}
        for name in (*REAL_SETS, "table"):
            raw, kept, truth = sets[name]
            P = proba(raw)
            labels, _ = decide(model, P, model.unknown_threshold_, np.nan_to_num(raw))
            far = outside(kept, model.classes_[P.argmax(axis=1)])
            for t in tests:
                labels = np.where(far[t] > margin[t], "unknown", labels)
            cells[name] = (labels, truth)
        known = [(lab[np.isin(t, classes)], t[np.isin(t, classes)]) for n, (lab, t) in cells.items() if n != "table"]
        right = sum(int((lab == t).sum()) for lab, t in known)
        n_known = sum(len(t) for _, t in known)
        lab, t = cells["others"]
        other = ~np.isin(t, classes)
        balls = cells["balls"][0]
        lab_t, t_t = cells["table"]
        clutter = t_t == CLUTTER
        print(f"| {' + '.join(tests) or 'the shipped rule'} | {right} of {n_known} | "
              f"{int((lab[other] == 'unknown').sum())} of {int(other.sum())} | "
              f"{int((balls == 'unknown').sum())} of {len(balls)} | "
              f"{int((lab_t[~clutter] == t_t[~clutter]).sum())} of {int((~clutter).sum())} | "
              f"{int((lab_t[clutter] == 'unknown').sum())} of {int(clutter.sum())} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
