"""What SHOT needs on the paper's protocols: support radius, training descriptors, aggregation.

Runs DBNClassifier.paper() on paper-instance and paper-category of a demo's generated data
(``dbn3d demo`` writes it to demo-out/data) with SHOT at 3 and 5 cm, 6 / 20 / all training
descriptors a view, and the view's class from the plain mean log-posterior of its keypoints or
with the training prior of descriptors divided out (what the Recognizer does).

Usage: python benchmarks/shot_ablation.py [--demo demo-out] [--out /tmp/shot-ablation]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from dbn3d.evaluate import make_model
from dbn3d.pipeline import Recognizer
from dbn3d.protocols import make_splits
from dbn3d.report import md_table
from dbn3d.store import extract

SETTINGS = [(0.03, 6), (0.03, None), (0.05, 6), (0.05, 20)]


def _accuracies(store, protocol, cap, seed=0):
    """(plain, prior divided out) view accuracy %, both through the Recognizer itself."""
    split = make_splits(protocol, store.views, seed=seed)[0]
    labels = store.labels(split.task)
    rec = Recognizer(descriptor="shot", classifier=make_model("dbn-paper", seed=seed),
                     max_descriptors_per_view=cap, random_state=seed, fusion="local")
    rec.fit_descriptors(store.per_view(split.train), labels[split.train])
    test, truth = store.per_view(split.test), labels[split.test]
    corrected = rec.labels_from_proba(rec.proba_from_descriptors(test))
    rec.descriptor_prior_ = None  # the plain product of the keypoints' posteriors
    plain = rec.labels_from_proba(rec.proba_from_descriptors(test))
    return 100 * np.mean(plain == truth), 100 * np.mean(corrected == truth)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--demo", default="demo-out")
    parser.add_argument("--out", default="/tmp/shot-ablation")
    args = parser.parse_args()
    rows = []
    for radius, cap in SETTINGS:
        store = extract(Path(args.demo) / "data", Path(args.out) / f"shot_r{radius}", descriptor="shot",
                        support_radius=radius, every=3, workers=2, progress=False)
        row = {"support radius m": radius, "training descriptors a view": cap or "all"}
        for protocol in ("paper-instance", "paper-category"):
            plain, corrected = _accuracies(store, protocol, cap)
            row[f"{protocol} % plain"] = f"{plain:.1f}"
            row[f"{protocol} % prior divided out"] = f"{corrected:.1f}"
        rows.append(row)
        print(md_table(rows[-1:], list(row)), flush=True)
    print(md_table(rows, list(rows[0])))


if __name__ == "__main__":
    main()
