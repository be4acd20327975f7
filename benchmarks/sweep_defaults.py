"""The measured sweep behind the Recognizer's defaults (support radius, SIFT smallest scale).

For each setting: keypoints and valid descriptors per view on the *real* Washington views of
tests/data (they must give enough keypoints on real objects), and the leave-sequence-out
instance accuracy of a linear SVM (fast, and a fair proxy for descriptor quality) on a generated
dataset, for CSHOT and for SHOT (shape alone, which needs the wider support most).
Usage: python benchmarks/sweep_defaults.py [--out /tmp/sweep]
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

from dbn3d.bench import DEFAULT_DATA
from dbn3d.datasets.synthetic import generate
from dbn3d.datasets.washington import load_view, scan
from dbn3d.description import DEFAULT_SIFT, describe
from dbn3d.evaluate import evaluate_protocol
from dbn3d.report import md_table
from dbn3d.store import extract

SETTINGS = [(0.02, 0.003), (0.03, 0.003), (0.05, 0.003), (0.03, 0.002), (0.03, 0.005)]


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="/tmp/dbn3d-sweep")
    out = Path(parser.parse_args().out)
    data = out / "data"
    generate(data, instances=2, frames=6, seed=5, workers=2, progress=False)
    real = scan(DEFAULT_DATA / "washington")
    rows = []
    for radius, scale in SETTINGS:
        params = {**DEFAULT_SIFT, "min_scale": scale}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            per_view = [describe(load_view(v), support_radius=radius, keypoint_params=params) for v in real]
        store = extract(data, out / f"store_r{radius}_s{scale}", support_radius=radius, keypoint_params=params,
                        workers=2, progress=False)
        result = evaluate_protocol(store, "lai-instance", "linear-svm", max_descriptors_per_view=8, max_descriptors=None)
        shot_store = extract(data, out / f"shot_r{radius}_s{scale}", descriptor="shot", support_radius=radius,
                             keypoint_params=params, workers=2, progress=False)
        shot = evaluate_protocol(shot_store, "lai-instance", "linear-svm", max_descriptors_per_view=8, max_descriptors=None)
        rows.append({"support radius m": radius, "SIFT min scale m": scale,
                     "real views: keypoints (min / median)": f"{min(d.n_keypoints for d in per_view)} / "
                                                            f"{int(np.median([d.n_keypoints for d in per_view]))}",
                     "real views: NaN rows": sum(d.n_nan for d in per_view),
                     "generated: lai-instance % CSHOT": f"{100 * result.summary()['accuracy']:.1f}",
                     "generated: lai-instance % SHOT": f"{100 * shot.summary()['accuracy']:.1f}",
                     "extraction views/s (2 workers)": f"{store.n_extracted / store.extraction_seconds:.1f}"})
    print(md_table(rows, list(rows[0])))


if __name__ == "__main__":
    main()
