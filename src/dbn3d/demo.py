"""``dbn3d demo``: the main job on the embedded default data, ending in a report.

Generates the default synthetic dataset (and a ``shifted``-style one for cross-style testing)
if absent, extracts the keypoint descriptors (and the colour-shape whole-view descriptor), runs
``paper-instance``, ``paper-category``, ``lai-instance``, ``lai-category`` (3 seeded trials) and
``cross-style`` with the DBNs and the baselines, then the default Recognizer fused with the
whole-view descriptor (and that descriptor alone) on the last three; then renders generated
tabletop scenes, trains a category model on every view and scores the scene step (detection
recall, precision and AP at IoU >= 0.5); writes the report and prints the headline table.

Three sizes (:data:`SIZES`), the same stages in each: ``standard`` (``dbn3d demo``, ``make
demo``: every stage on a dataset sized to finish in about four minutes on two cores),
``quick`` (a smoke run of about a minute; ``make test`` runs it) and ``full`` (every model
on SHOT, CSHOT and FPFH at the sizes of docs/demo.md: about 35 minutes).
"""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import numpy as np

from ._atomic import FolderLock, atomic_write_text
from .datasets import CATEGORIES
from .datasets.scenes import scan_scenes
from .datasets.synthetic import generate
from .datasets.synthetic.scenes import generate_scenes
from .detection import evaluate_scenes
from .errors import OutputLockedError
from .evaluate import RunCache, evaluate_cross, evaluate_protocol, n_splits, write_report
from .store import extract

FULL = {"small_models": False, "n_trials": 3, "instances": 3, "frames": 24, "shifted_frames": 9, "every": 3, "max_descriptors": 5000, "scenes": 4,
        "scene_frames": 5,
        "models": {"cshot": ["dbn-regularized", "dbn-paper", "linear-svm", "rbf-svm", "random-forest", "knn"],
                   "shot": ["dbn-regularized", "dbn-paper", "linear-svm", "random-forest", "knn"],
                   "fpfh": ["dbn-regularized", "random-forest", "knn"]},
        "fused": {"cshot": ["dbn-regularized"]}}
# the default: full-size data of 3 instances a category, small DBNs (quick=True models), the default
# Recognizer and the baselines on CSHOT and SHOT
STANDARD = {"small_models": True, "n_trials": 3, "instances": 3, "frames": 8, "shifted_frames": 4, "every": 2, "max_descriptors": 2000,
            "scenes": 2, "scene_frames": 3,
            "models": {"cshot": ["dbn-regularized", "dbn-paper", "rbf-svm", "random-forest", "knn"],
                       "shot": ["dbn-regularized", "random-forest", "knn"]},
            "fused": {"cshot": ["dbn-regularized"]}}
# the smoke run: 5 categories (apple and tomato alike in shape), 2 instances, CSHOT, small models, one
# trial of the trial protocols
QUICK = {"small_models": True, "n_trials": 1, "categories": ("apple", "bowl", "coffee_mug", "food_box", "tomato"),
         "instances": 2, "frames": 4, "shifted_frames": 2, "every": 1, "max_descriptors": 600, "scenes": 1,
         "scene_frames": 2, "scene_max_descriptors": 600,
         "models": {"cshot": ["dbn-regularized", "linear-svm", "knn"]},
         "fused": {"cshot": ["dbn-regularized"]}}
SIZES = {"quick": QUICK, "standard": STANDARD, "full": FULL}
PROTOCOLS = ("paper-instance", "paper-category", "lai-instance", "lai-category")
# FPFH at 3 cm (its SPFH over every neighbour's neighbourhood grows with the square of the radius).
# The quick run describes CSHOT alone (SHOT is its first 352 values; tests/features/test_fpfh.py runs FPFH
# through the store and the Recognizer).
SUPPORT_RADIUS = {"fpfh": 0.03}


def run_demo(out: Path, size: str = "standard", workers: int = 2, seed: int = 0) -> int:
    """Run the demo of ``size`` (a key of :data:`SIZES`) into ``out``; returns the exit code."""
    if size not in SIZES:
        raise ValueError(f"size must be one of {', '.join(SIZES)}, got {size!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # one demo a folder: two would write the same data, stores and report at once
    with FolderLock(out, error=OutputLockedError, doing="another dbn3d demo is writing this folder"):
        return _run_demo(out, size, workers, seed)


def _run_demo(out: Path, size: str, workers: int, seed: int) -> int:
    cfg = SIZES[size]
    quiet = size == "quick"  # the smoke run shows no bars
    quick = cfg["small_models"]
    timings = {}
    t = time.perf_counter()
    data, shifted = out / "data", out / "data-shifted"
    categories = list(cfg.get("categories", CATEGORIES))
    generate(data, categories=categories, instances=cfg["instances"], frames=cfg["frames"], seed=seed,
             workers=workers, progress=not quiet)
    generate(shifted, categories=categories, instances=cfg["instances"], frames=cfg["shifted_frames"], seed=seed + 1,
             style="shifted", workers=workers, progress=not quiet)
    generate_scenes(data / "scenes", scenes=cfg["scenes"], frames=cfg["scene_frames"], instances=cfg["instances"],
                    categories=categories, seed=seed, progress=not quiet)
    timings["generate datasets"] = time.perf_counter() - t
    stores = {}
    for descriptor in cfg["models"]:
        t = time.perf_counter()
        radius = {"support_radius": SUPPORT_RADIUS[descriptor]} if descriptor in SUPPORT_RADIUS else {}
        stores[descriptor] = extract(data, out / "features" / descriptor, descriptor=descriptor, every=cfg["every"],
                                     workers=workers, progress=not quiet, **radius)
        stores[descriptor + "-shifted"] = extract(shifted, out / "features" / f"{descriptor}-shifted",
                                                  descriptor=descriptor, every=cfg["every"], workers=workers,
                                                  progress=not quiet, **radius)
        timings[f"extract {descriptor.upper()}"] = time.perf_counter() - t
    from tqdm.auto import tqdm

    results = []
    per_model = {d: sum(n_splits(stores[d], p, seed=seed, n_trials=cfg["n_trials"]) for p in PROTOCOLS) + 1 for d in cfg["models"]}
    fused_runs = {d: 2 * (sum(n_splits(stores[d], p, seed=seed, n_trials=cfg["n_trials"]) for p in ("lai-instance", "lai-category"))
                          + 1) for d in cfg["fused"]}
    total = sum(per_model[d] * len(m) for d, m in cfg["models"].items()) + \
        sum(fused_runs[d] * len(m) for d, m in cfg["fused"].items())
    # one bar over every train/test run of the evaluation (rate and ETA), labelled with the protocol and model
    bar = tqdm(total=total, unit="run", desc="evaluating", file=sys.stderr, disable=quiet, dynamic_ncols=True)
    # finished runs are kept: a demo stopped part-way and started again trains only what is left
    cache = RunCache(out / "report" / "runs")

    def timed(name, t, reused_before):
        reused = cache.reused - reused_before
        timings[name + (f" ({reused} runs reused)" if reused else "")] = time.perf_counter() - t

    for descriptor in cfg["models"]:
        for model in cfg["models"][descriptor]:
            t, r = time.perf_counter(), cache.reused
            for protocol in PROTOCOLS:
                results.append(evaluate_protocol(stores[descriptor], protocol, model, seed=seed, quick=quick,
                                                 max_descriptors=cfg["max_descriptors"], n_trials=cfg["n_trials"], progress=bar,
                                                 cache=cache))
            results.append(evaluate_cross(stores[descriptor], stores[descriptor + "-shifted"], model, seed=seed,
                                          quick=quick, max_descriptors=cfg["max_descriptors"], progress=bar,
                                          cache=cache))
            timed(f"train + test {model} on {descriptor.upper()}", t, r)
            if not quiet:
                bar.write(f"  {descriptor} {model}: {time.perf_counter() - t:.0f} s", file=sys.stderr)
    # the Recognizer's default, fused with the whole-view descriptor, and that descriptor alone,
    # where the random splits do not already saturate
    for descriptor, models in cfg["fused"].items():
        for model in models:
            t, r = time.perf_counter(), cache.reused
            for fusion in ("global", "fused"):
                for protocol in ("lai-instance", "lai-category"):
                    results.append(evaluate_protocol(stores[descriptor], protocol, model, seed=seed, quick=quick,
                                                     max_descriptors=cfg["max_descriptors"], n_trials=cfg["n_trials"],
                                                     fusion=fusion, progress=bar, cache=cache))
                results.append(evaluate_cross(stores[descriptor], stores[descriptor + "-shifted"], model, seed=seed,
                                              quick=quick, max_descriptors=cfg["max_descriptors"], fusion=fusion,
                                              progress=bar, cache=cache))
            timed(f"global + fused {model} on {descriptor.upper()}", t, r)
    bar.close()
    # scenes: a category model of every generated view (the Recognizer's default, fused) finds,
    # labels and locates the objects of the generated tabletop scenes
    t = time.perf_counter()
    model, reused = _scene_model(stores["cshot"], out / "models" / "scene", seed, quick, cache,
                                 max_descriptors=cfg.get("scene_max_descriptors"))
    scenes = evaluate_scenes(scan_scenes(data / "scenes"), model, source="the generated tabletop scenes")
    timings[f"scenes: {'category model reused' if reused else 'train category model'} + segment and label"] = \
        time.perf_counter() - t
    n_views = len(stores["cshot"])
    note = (f"Data: the generated Washington-style dataset ({n_views} views used: {len(categories)} categories x "
            f"{cfg['instances']} instances x 3 videos x {cfg['frames'] // cfg['every']} frames), and for cross-style "
            f"a 'shifted' one ({len(stores['cshot-shifted'])} views). These are synthetic views: compare with the "
            "published figures only as a check of the pipeline, not of the method on real objects.")
    report = write_report(results, out / "report", command="dbn3d demo " + " ".join(shlex.quote(a) for a in sys.argv[2:]),
                          timings=timings, parameters={**{k: v for k, v in cfg.items() if k != "models"},
                                                       "models": cfg["models"], "size": size, "seed": seed,
                                                       "workers": workers},
                          data_note=note, scenes=scenes)
    cache.prune()
    print(_headline(results))
    s = scenes.summary()
    print(f"\nscenes ({s['frames']} generated frames): recall {s['recall']:.3f}, precision {s['precision']:.3f}, "
          f"AP {s['ap']:.3f} at IoU >= 0.5; label accuracy {s['label_accuracy']:.3f}")
    print("\n" + " | ".join(f"{k}: {v:.0f} s" for k, v in timings.items()))
    print(f"\nreport: {report} (and report.html, metrics.json, figures/)")
    return 0


SCENE_MODEL = {"model": "dbn-regularized", "fusion": "fused"}  # the scene step's category model (and its key's)


def _scene_model(store, folder: Path, seed: int, quick: bool, cache: RunCache, max_descriptors: int | None = None):
    """The scene step's category model (the default fused Recognizer trained on every view of
    ``store``, on at most ``max_descriptors`` local descriptors if given) and whether it was reused:
    a demo stopped after training it, or run again, loads the one saved in ``folder`` when its
    ``KEY`` file holds the run cache's key of the same store, settings and dbn3d code;
    otherwise (or if that model does not load) it is trained and saved, the key written last."""
    from .errors import PipelineFormatError
    from .evaluate import make_model
    from .pipeline import Recognizer
    from .protocols import task_groups

    everything = np.arange(len(store))
    key = cache.key(store, store, "scene-model", everything, [], **SCENE_MODEL, seed=seed, quick=quick,
                    max_descriptors=max_descriptors)
    stamp = folder / "KEY"
    if stamp.is_file() and stamp.read_text().strip() == key:
        try:
            return Recognizer.load(folder), True
        except PipelineFormatError:
            pass  # damaged since: trained again
    stamp.unlink(missing_ok=True)  # a model half rewritten is never taken for the key's
    model = Recognizer.from_store(store, classifier=make_model(SCENE_MODEL["model"], seed=seed, quick=quick),
                                  fusion=SCENE_MODEL["fusion"], random_state=seed, max_descriptors=max_descriptors)
    model.fit_descriptors(store.per_view(everything), store.labels("category"),
                          groups=task_groups("category", store.views, everything),
                          global_descriptors=store.globals(everything))
    model.save(folder)
    atomic_write_text(stamp, key + "\n")
    return model, False


def _headline(results) -> str:
    lines = [f"{'protocol':<16} {'descriptor':<10} {'model':<20} {'accuracy':>9}"]
    for r in results:
        s = r.summary()
        std = f" ± {100 * s['std']:.1f}" if s["std"] is not None else ""
        lines.append(f"{s['protocol']:<16} {s['descriptor']:<10} {s['model']:<20} {100 * s['accuracy']:>8.1f}%{std}")
    return "\n".join(lines)
