"""Does a model trained on generated views recognise real ones?

Trains the default fused category Recognizer on a generated dataset (or loads a saved model) and
tests it on every real view in ``shared/data``:

* the real views of the model's categories (``washington-sample``: crops and PCDs, one per view
  name; the views of ``washington-other-categories`` whose category the model knows; the 371 real
  apple views of ``washington-apples``): category accuracy of the local expert (CSHOT at SIFT
  keypoints), the whole-view expert and the fused model, per category and per view;
* real views of categories the model does not know (the rest of ``washington-other-categories``,
  31 PCDs of 25 categories, and the 383 real ball views of ``washington-balls``): what it calls
  them and how many it rejects as ``unknown``;
* a realism measure: a classifier two-sample test per category (a random forest told to separate
  real from generated CSHOT descriptors of the same category, 5-fold cross-validated accuracy on
  balanced samples: 50 % = indistinguishable, 100 % = always told apart), beside the statistics a
  recogniser sees (points and keypoints per view, CIELab colour, extents).

Usage::

    python benchmarks/transfer.py --train GENERATED_ROOT --work DIR [--out transfer.md]
    python benchmarks/transfer.py --model pretrained --train-store STORE --work DIR [--heldout HELD_STORE]
    python benchmarks/transfer.py --model MODEL --work DIR

A model without ``--train-store`` is tested with its own feature settings; the realism measure,
which compares with its training views, is then left out.

``--heldout``: a store of generated views of instances the model never saw (another seed), for
the calibration section (ECE and the reliability diagram, beside the real views').

``--train`` is a ``dbn3d generate`` folder (extracted into ``DIR/train``; reused when there).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
SCENES = Path(__file__).resolve().parents[1] / "tests" / "data" / "rgbd-scenes"
REAL_SETS = {  # name -> (root, kinds)
    "sample": ("washington-sample", ("pcd", "crop")),
    "others": ("washington-other-categories", ("pcd",)),
    "apples": ("washington-apples", ("crop",)),
    "balls": ("washington-balls", ("crop", "pcd")),
}


FEATURE_KEYS = ("descriptor", "keypoints", "support_radius", "normal_radius", "keypoint_params", "voxel_leaf",
                "global_descriptor")


def _extract(root, folder, features, workers):
    """The store of the views under ``root`` with ``features`` (a store's or a model's feature
    settings; {}: the defaults) in ``folder``, extracted unless a finished one with them is there."""
    from dbn3d.store import FeatureStore, extract

    folder = Path(folder)
    params = {k: features[k] for k in FEATURE_KEYS if k in features}
    if (folder / "meta.json").exists():
        try:
            store = FeatureStore(folder)
        except Exception:  # an unfinished extraction resumes below
            pass
        else:
            if all(store.features.get(k) == v for k, v in params.items()):
                return store
            raise SystemExit(f"{folder} holds views described otherwise than {params}: give another --work")
    return extract(root, folder, workers=workers, progress=True, **params)


def _closed_set(model, P) -> np.ndarray:
    """The most probable class of each row ('unknown' only for a view that has no evidence)."""
    out = np.full(len(P), "unknown", dtype=object)
    ok = ~np.isnan(P).any(axis=1)
    out[ok] = model.classes_[np.argmax(P[ok], axis=1)]
    return out


def _confidence(P) -> np.ndarray:
    return np.where(np.isnan(P).any(axis=1), 0.0, np.nanmax(np.where(np.isnan(P), -1, P), axis=1))


def two_sample_accuracy(real: np.ndarray, generated: np.ndarray, seed: int = 0, max_rows: int = 2000) -> float:
    """Cross-validated accuracy of a random forest separating ``real`` from ``generated`` rows
    (balanced samples of at most ``max_rows`` each); 0.5 = indistinguishable."""
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.model_selection import StratifiedKFold, cross_val_score

    rng = np.random.default_rng(seed)
    n = min(len(real), len(generated), max_rows)
    if n < 10:
        return float("nan")
    X = np.vstack([real[rng.choice(len(real), n, replace=False)], generated[rng.choice(len(generated), n, replace=False)]])
    y = np.r_[np.ones(n), np.zeros(n)]
    rf = RandomForestClassifier(n_estimators=100, min_samples_leaf=2, n_jobs=2, random_state=seed)
    cv = StratifiedKFold(5, shuffle=True, random_state=seed)
    return float(cross_val_score(rf, X, y, cv=cv).mean())


def _view_stats(store, indices):
    """Per view: keypoints; CIELab mean and extents when the store holds them (colour-shape: 144
    histogram bins, L a b mean and spread, 3 covariance roots, 3 extents, 16 D2 bins; shape: the
    last 22 of those)."""
    G = store.globals(indices)
    out = {"keypoints": np.array([store.views[i].count for i in indices])}
    name = store.features.get("global_descriptor")
    if name == "colour-shape":
        out["lab_mean"], out["extent"] = G[:, 144:147], G[:, 153:156]
    elif name == "shape":
        out["extent"] = G[:, 3:6]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", help="a dbn3d generate folder to train on")
    ap.add_argument("--train-store", help="its feature store (default WORK/train)")
    ap.add_argument("--model", help="a saved model (or 'pretrained') instead of training one")
    ap.add_argument("--work", required=True)
    ap.add_argument("--out", default=None, help="Markdown report (default WORK/transfer.md)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-descriptors", type=int, default=None, help="the Recognizer's training budget")
    ap.add_argument("--realism-only", action="store_true", help="only the realism measure (no model)")
    ap.add_argument("--shared", default=str(SHARED), help="the shared data folder (default: %(default)s)")
    ap.add_argument("--heldout", default=None, help="a store of generated views of other instances (another seed) "
                    "for the calibration section")
    ap.add_argument("--reliability-png", default=None, help="where to write the reliability diagram "
                    "(default WORK/reliability.png)")
    args = ap.parse_args(argv)

    from dbn3d.pipeline import Recognizer
    from dbn3d.protocols import task_groups
    from dbn3d.store import FeatureStore

    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    train_store = Path(args.train_store or work / "train")
    if args.train:
        train = _extract(args.train, train_store, {}, args.workers)
    elif args.train_store or not args.model:
        train = FeatureStore(train_store)
    else:
        train = None
    model = None
    if args.realism_only:
        pass
    elif args.model:
        from dbn3d.pretrained_model import pretrained

        model = pretrained() if args.model == "pretrained" else Recognizer.load(args.model)
    else:
        idx = np.arange(len(train))
        model = Recognizer.from_store(train, random_state=args.seed, unknown_threshold="auto",
                                      max_descriptors=args.max_descriptors)
        model.fit_descriptors(train.per_view(idx), train.labels("category"),
                              groups=task_groups("category", train.views, idx),
                              global_descriptors=train.globals(idx), progress=True)
        model.save(work / "model")
    features = train.features if train is not None else model.feature_params().as_dict()
    tag = f"{features['descriptor']}-{features.get('global_descriptor')}"
    real = {name: _extract(Path(args.shared) / root, work / f"real-{name}-{tag}", features, args.workers)
            for name, (root, _) in REAL_SETS.items()}

    S = real["sample"]
    idx = list(range(len(S)))  # extract keeps one release of each view name (datasets.washington.scan)
    truth = np.array([S.views[i].category for i in idx])
    known = set(map(str, model.classes_)) if model is not None else set()
    # every real view of a category the model knows (store, index), and of the others
    taught = [(st, i) for name in ("sample", "others", "apples") for st in [real[name]]
              for i in range(len(st)) if st.views[i].category in known]
    untaught = {name: [i for i in range(len(real[name])) if real[name].views[i].category not in known]
                for name in ("others", "balls")}
    f = features
    source = f"`{train.meta.get('root')}`" if train is not None else f"`{args.model}`'s training views"
    lines = [f"# Transfer: trained on {source}, tested on the real views of `shared/data`", "",
             (f"Training set: {len(train)} generated views" if train is not None else "Features:")
             + f" ({f['descriptor']} + {f.get('global_descriptor')}, voxel leaf {f.get('voxel_leaf')}, "
               f"SIFT {f.get('keypoint_params')})" +
             (f", fusion weight {model.fusion_weight_:.2f}." if model is not None else "."), ""]
    summary = {}
    if model is not None:
        summary.update(accuracy_section(lines, model, taught, untaught, real))
        held = FeatureStore(args.heldout) if args.heldout else None
        png = Path(args.reliability_png or work / "reliability.png")
        summary["ece"] = calibration_section(lines, model, taught, held, png)
    if train is not None:
        summary["two_sample"] = realism_section(lines, train, S, idx, truth, args.seed)
    lines += ["", f"({time.perf_counter() - t0:.0f} s; `python benchmarks/transfer.py {' '.join(argv or sys.argv[1:])}`)"]
    out = Path(args.out or work / "transfer.md")
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    return 0


def _margin(model, attribute="size_margin_") -> str:
    margin = getattr(model, attribute, None)
    return "none" if margin is None else f"{margin:.2f}"


_SILHOUETTES = {}


def _view_silhouettes(model, st, indices):
    """(n, 2) the silhouettes without shadow points of a store's views, read from its dataset's files
    (the open set's proportions test: ``predict`` measures them on the clouds it reads); None for a
    model without that test."""
    if getattr(model, "aspect_margin_", None) is None:
        return None
    from dbn3d.datasets.washington import load_view, scan
    from dbn3d.features.whole import veil_free_silhouette

    key = str(st.folder)
    if key not in _SILHOUETTES:
        files = {(v.name, v.kind): v for v in scan(st.meta["root"], releases="all")}
        _SILHOUETTES[key] = np.array([veil_free_silhouette(load_view(files[(v.name, v.kind)])) for v in st.views])
    return _SILHOUETTES[key][list(indices)]


def _rows(views):
    """Per-view descriptor lists and whole-view descriptors of (store, index) pairs."""
    per_view = [st.per_view([i])[0] for st, i in views]
    G = np.vstack([st.globals([i]) for st, i in views]) if views else None
    return per_view, G


def accuracy_section(lines, model, taught, untaught, real) -> dict:
    """Category accuracy per expert on the real views of the model's categories and the scene
    objects; what it calls the others (the open set)."""
    experts = ("local", "global", "fused") if model.fusion == "fused" else (model.fusion,)
    per_view, G = _rows(taught)
    truth = np.array([st.views[i].category for st, i in taught])
    preds, conf = {}, {}
    for e in experts:
        # the model's own output (temperature-scaled, as predict sees it); an expert's alone is unscaled
        P = model.proba_from_descriptors(per_view, G, expert=None if e == model.fusion else e)
        preds[e] = _closed_set(model, P)  # accuracy is the closed set's; rejection is measured below
        conf[e] = _confidence(P)
    cats = sorted(set(truth))
    lines += [f"## Real views of the model's {len(model.classes_)} categories (category accuracy %)", "",
              "| category (views) | " + " | ".join(experts) + " |", "|---|" + "---|" * len(experts)]
    for c in cats:
        m = truth == c
        lines.append(f"| {c} ({m.sum()}) | " + " | ".join(f"{100 * np.mean(preds[e][m] == c):.0f}" for e in experts) + " |")
    lines.append(f"| **all ({len(truth)})** | " + " | ".join(f"**{100 * np.mean(preds[e] == truth):.1f}**"
                                                           for e in experts) + " |")
    per_cat = np.mean([np.mean(preds[model.fusion][truth == c] == c) for c in cats])
    lines += ["", f"Mean over the categories (each category counts once): **{100 * per_cat:.1f} %**."]
    lines += ["", "| view | truth | " + " | ".join(experts) + " |", "|---|---|" + "---|" * len(experts)]
    for k, (st, i) in enumerate(taught):
        if st.views[i].category == "apple":
            continue  # 371 rows of one category: in the table above
        lines.append(f"| {st.views[i].name} ({st.views[i].kind}) | {truth[k]} | " +
                     " | ".join(f"{preds[e][k]} ({conf[e][k]:.2f})" for e in experts) + " |")

    # real objects on a table (RGB-D Scenes table_1 frames in the repository's test data)
    from dbn3d.datasets.scenes import scan_scenes
    from dbn3d.detection import evaluate_scenes
    from dbn3d.openset import decide
    from dbn3d.scene import SceneParams

    m = evaluate_scenes(scan_scenes(SCENES), model, params=SceneParams(min_confidence=0.0)).metrics
    n_scene, right_scene = m["n_known_found"], round(m["label_accuracy"] * m["n_known_found"])
    n_all = len(truth) + n_scene
    right_all = int(np.sum(preds[model.fusion] == truth)) + right_scene
    lines += ["", f"RGB-D Scenes `table_1` (5 frames): {n_scene} objects of the model's categories found, "
              f"**{right_scene}/{n_scene}** labelled right by the {model.fusion} model. All real views of its "
              f"categories: **{right_all}/{n_all} ({100 * right_all / n_all:.1f} %)**."]

    # open set
    main_e = model.fusion
    lines += ["", "## Objects of other categories (open set)", "",
              "Confidence = the model's highest posterior. Rejected = below the threshold.", ""]
    sets = {f"real views of its categories ({len(truth)})": conf[main_e],
            f"of those, right ({int(np.sum(preds[main_e] == truth))})": conf[main_e][preds[main_e] == truth]}
    P = model.proba_from_descriptors(per_view, G)
    S = None if getattr(model, "aspect_margin_", None) is None else np.vstack(
        [_view_silhouettes(model, st, [i]) for st, i in taught])
    said = decide(model, P, None, G, S)[1]
    right = preds[main_e] == truth
    ruled = {f"real views of its categories ({len(truth)})": [w for w in said if w],
             f"of those, right ({int(right.sum())})": [w for w, r in zip(said, right, strict=True) if w and r]}
    called = {}
    for name, ii in untaught.items():
        st = real[name]
        P = model.proba_from_descriptors(st.per_view(ii), st.globals(ii))
        sets[f"{name}, categories it does not know ({len(ii)})"] = _confidence(P)
        ruled[f"{name}, categories it does not know ({len(ii)})"] = [
            w for w in decide(model, P, None, st.globals(ii), _view_silhouettes(model, st, ii))[1] if w]
        for c, label in zip((st.views[i].category for i in ii), _closed_set(model, P), strict=True):
            called.setdefault(c, []).append(str(label))
    thresholds = (0.5, 0.6, 0.7, 0.8, 0.9)
    lines += ["| views | median confidence | " + " | ".join(f"rejected at {t}" for t in thresholds) + " |",
              "|---|---|" + "---|" * len(thresholds)]
    for name, c in sets.items():
        lines.append(f"| {name} | {np.median(c):.2f} | " + " | ".join(f"{100 * np.mean(c < t):.0f} %" for t in thresholds) + " |")
    thr = getattr(model, "unknown_threshold_", None) or getattr(model, "calibrated_threshold_", None)
    if thr is not None:
        lines += ["", f"The model's calibrated threshold (chosen on generated views): {thr:.3f}; rejected: " +
                  ", ".join(f"{name} {100 * np.mean(c < thr):.0f} %" for name, c in sets.items())]
        lines += ["", "Its open-set rule (`dbn3d.openset.decide`: the threshold, a view smaller than every "
                  f"training view of its class, size margin {_margin(model)}, and proportions outside its class's, "
                  f"aspect margin {_margin(model, 'aspect_margin_')}): unknown " +
                  ", ".join(f"{name} {100 * len(w) / len(sets[name]):.0f} % ({sum('silhouette' in x for x in w)} "
                            f"by their size, {sum('proportions' in x for x in w)} by their proportions)"
                            for name, w in ruled.items())]
    lines += ["", "What it calls them (closed set): " + "; ".join(
        f"{c} → " + ", ".join(f"{lab} {n}" for lab, n in sorted(
            ((lab, labels.count(lab)) for lab in set(labels)), key=lambda t: -t[1]))
        for c, labels in sorted(called.items()))]
    return {"accuracy": {e: float(np.mean(preds[e] == truth)) for e in experts}, "mean_per_category": float(per_cat),
            "scenes": [right_scene, n_scene], "all_real": [right_all, n_all]}


def calibration_section(lines, model, taught, held, png: Path) -> dict:
    """ECE and the reliability diagram of the fused model's confidence on the real views of its
    categories (and on generated views of held-out instances, when given)."""
    from dbn3d.calibration import expected_calibration_error, reliability_png

    sets = {}
    per_view, G = _rows(taught)
    P = model.proba_from_descriptors(per_view, G)
    truth = np.array([st.views[i].category for st, i in taught])
    sets["real views of its categories"] = (_confidence(P), _closed_set(model, P) == truth)
    if held is not None:
        ii = [i for i in range(len(held)) if held.views[i].category in set(map(str, model.classes_))]
        Ph = model.proba_from_descriptors(held.per_view(ii), held.globals(ii))
        sets["generated, held-out instances"] = (_confidence(Ph),
                                                 _closed_set(model, Ph) == np.array([held.views[i].category for i in ii]))
    png.parent.mkdir(parents=True, exist_ok=True)
    png.write_bytes(reliability_png(sets, title="The shipped model's confidence"))
    lines += ["", "## Calibration", "", "Expected calibration error of the highest posterior (10 equal bins; "
              f"diagram: `{png}`):", "", "| views | n | accuracy | mean confidence | ECE |", "|---|---|---|---|---|"]
    out = {}
    for name, (c, ok) in sets.items():
        out[name] = expected_calibration_error(c, ok)
        lines.append(f"| {name} | {len(c)} | {100 * ok.mean():.1f} % | {c.mean():.3f} | **{out[name]:.3f}** |")
    return out


def realism_section(lines, train, S, idx, truth, seed) -> float:
    """The two-sample test per category beside the view statistics; returns its mean."""
    lines += ["", "## Realism: real against generated views of the same category", "",
              "Two-sample test: a random forest separating real from generated CSHOT rows (5-fold CV accuracy; "
              "50 % = indistinguishable). Keypoints a view; L*, a*, b* means (PCL's normalised units) and "
              "extents (m, principal axes) from the whole-view descriptor.", "",
              "| category | two-sample % | keypoints real / gen | L a b real | L a b gen | extents real | extents gen |",
              "|---|---|---|---|---|---|---|"]
    gen_cat = train.labels("category")
    accs = []
    for c in sorted(set(truth)):
        ri = [i for i in idx if S.views[i].category == c]
        gi = np.flatnonzero(gen_cat == c)
        R = np.concatenate(S.per_view(ri))
        Gd = np.concatenate(train.per_view(gi[:: max(1, len(gi) // 60)]))
        acc = two_sample_accuracy(R, Gd, seed)
        accs.append(acc)
        rs, gs = _view_stats(S, ri), _view_stats(train, gi)
        row = [c, f"{100 * acc:.1f}", f"{rs['keypoints'].mean():.0f} / {gs['keypoints'].mean():.0f}"]
        for key, digits in (("lab_mean", 2), ("extent", 3)):
            row += [" ".join(f"{x:.{digits}f}" for x in st[key].mean(0)) for st in (rs, gs)] if key in rs else ["–", "–"]
        lines.append("| " + " | ".join(row) + " |")
    lines.append(f"| **mean** | **{100 * np.nanmean(accs):.1f}** | | | | | |")
    return float(np.nanmean(accs))


if __name__ == "__main__":
    sys.exit(main())
