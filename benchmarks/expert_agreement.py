"""Do the keypoint expert and the whole view agree on real views, and is their disagreement an
open-set signal?

Every object ``dbn3d scene`` finds on the 5 RGB-D Scenes frames of ``tests/data/rgbd-scenes``
described in full (keypoints for each, as ``dbn3d predict`` describes a view), and the real views
of ``shared/data`` (the stores ``benchmarks/transfer.py --work W`` extracts), through the model's
open-set rule (``dbn3d.openset.decide`` on the fused posterior), then:

* **expert answers**: each table object's label by the keypoint expert alone, the whole view
  alone and both fused;
* **veto by probability**: ``unknown`` also where the keypoint expert gives the label less than TAU;
* **veto by rank**: ``unknown`` also where the label is not among the keypoint expert's K best;
* **fusion weight**: the keypoints' weight in the fused posterior (the model's temperature and
  threshold kept).

Per rule: the table's known objects right and clutter ``unknown``, the real views of the model's
categories that keep their right label, and the real views of other categories ``unknown``.

Usage::

    python benchmarks/transfer.py --model pretrained --work W      # the real stores, once
    python benchmarks/expert_agreement.py --work W [--model MODEL]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from more_categories import CLUTTER, table_objects
from transfer import REAL_SETS, _view_silhouettes

import dbn3d
from dbn3d.openset import UNKNOWN, decide
from dbn3d.orientation import turn_up
from dbn3d.store import FeatureStore


def table_views(model):
    """(per-view descriptors, whole views, silhouettes, truth) of the table's objects, described in full."""
    descs, truth = [], []
    for cloud, t, up, _ in table_objects(model):
        descs.append(model.describe(turn_up(cloud, up)))
        truth.append(t)
    return ([d.descriptors for d in descs], np.stack([d.global_descriptor for d in descs]),
            np.stack([d.silhouette for d in descs]), np.array(truth))


def real_views(model, work: Path):
    tag = f"{model.feature_params().as_dict()['descriptor']}-{model.global_descriptor}"
    out = {}
    for name in REAL_SETS:
        st = FeatureStore(work / f"real-{name}-{tag}")
        idx = list(range(len(st)))
        out[name] = (st.per_view(idx), st.globals(idx), _view_silhouettes(model, st, idx),
                     np.array([v.category for v in st.views]))
    return out


def answers(model, per, G, S, veto=None):
    """The open-set rule's labels, then ``unknown`` where ``veto(local posteriors, label columns)``."""
    labels = decide(model, model.proba_from_descriptors(per, G), None, G, S)[0].astype(object)
    if veto is not None:
        local = model.proba_from_descriptors(per, G, expert="local")
        cols = {c: k for k, c in enumerate(model.classes_)}
        named = np.flatnonzero((labels != UNKNOWN) & np.isfinite(local).all(axis=1))
        for i in named[veto(local[named], np.array([cols[labels[i]] for i in named]))]:
            labels[i] = UNKNOWN
    return labels


def summary(model, sets, veto=None) -> str:
    known = set(map(str, model.classes_))
    parts = []
    for name, (per, G, S, truth) in sets.items():
        labels = answers(model, per, G, S, veto)
        if name == "table":
            clutter = truth == CLUTTER
            parts.append(f"table {int((labels[~clutter] == truth[~clutter]).sum())}/{int((~clutter).sum())} right, "
                         f"clutter {int((labels[clutter] == UNKNOWN).sum())}/{int(clutter.sum())} unknown")
            continue
        taught = np.isin(truth, list(known))
        if taught.any():
            parts.append(f"{name} {int((labels[taught] == truth[taught]).sum())}/{int(taught.sum())} kept")
        if (~taught).any():
            parts.append(f"{name} untaught {int((labels[~taught] == UNKNOWN).sum())}/{int((~taught).sum())} unknown")
    return "; ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="benchmarks/transfer.py's --work folder")
    ap.add_argument("--model", default="pretrained")
    args = ap.parse_args()
    model = dbn3d.pretrained() if args.model == "pretrained" else dbn3d.Recognizer.load(args.model)
    sets = {"table": table_views(model), **real_views(model, args.work)}
    per, G, _, truth = sets["table"]
    experts = {e: model.proba_from_descriptors(per, G, expert=e) for e in ("local", "global", None)}
    print("Expert answers on the table's objects (closed set), truth: local / global / fused")
    for c in sorted(set(truth)):
        k = truth == c
        said = {e: model.classes_[np.nanargmax(np.nan_to_num(P[k], nan=-1.0), axis=1)] for e, P in experts.items()}
        named, counts = np.unique(said["local"], return_counts=True)
        local = ", ".join(f"{a} {n}" for a, n in zip(named, counts, strict=True))
        print(f"  {c}: " + " / ".join(f"{int((s == c).sum())} of {int(k.sum())}" for s in said.values())
              + (f"  (local: {local})" if c in (CLUTTER, "cap", "cereal_box") else ""))
    print(f"\nAs shipped (fused, keypoints for every view): {summary(model, sets)}")
    for tau in (0.001, 0.01, 0.1):
        print(f"veto by probability, tau {tau}: {summary(model, sets, lambda P, c, t=tau: P[np.arange(len(c)), c] < t)}")
    for k in (3, 6, 8):
        print(f"veto by rank, K {k}: "
              f"{summary(model, sets, lambda P, c, k=k: (P > P[np.arange(len(c)), c][:, None]).sum(axis=1) >= k)}")
    shipped = model.fusion_weight_
    for w in (0.0, 0.2, 0.3, 0.5):
        model.fusion_weight_ = w
        print(f"fusion weight {w}: {summary(model, sets)}")
    model.fusion_weight_ = shipped


if __name__ == "__main__":
    main()
