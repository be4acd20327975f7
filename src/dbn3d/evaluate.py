"""Experiments: protocols x models on stored features (the report is :mod:`dbn3d.report`).

``evaluate_protocol`` trains each model on a protocol's train views (descriptors from a feature
store: a budget of ``max_descriptors`` spread evenly over the views, and at most
``max_descriptors_per_view`` of each) and scores its test views, every descriptor of each, through the same
:class:`~dbn3d.pipeline.Recognizer` aggregation; :func:`dbn3d.report.write_report` (re-exported
here) writes ``report.md``, a self-contained ``report.html``, ``metrics.json`` and the PNG figures.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ._atomic import atomic_write_text
from ._validation import check_training_classes, class_noun, shown_names
from .errors import Dbn3dWarning
from .learn.models import DEFAULT_MODEL, GLOBAL_MODEL, MODELS, make_model
from .openset import UNKNOWN
from .pipeline import Recognizer
from .prediction import predictions
from .protocols import check_split, make_splits, validation_groups

__all__ = ["MODELS", "make_model", "evaluate_protocol", "evaluate_cross", "write_report", "PUBLISHED",
           "wilson_interval", "class_table", "default_local_part", "RunCache", "make_planned_runs", "check_protocol",
           "check_cross", "evaluate_all"]



def wilson_interval(correct: int, total: int, z: float = 1.96) -> tuple[float, float]:
    """95% binomial (Wilson score) confidence interval of an accuracy."""
    if total == 0:
        return (math.nan, math.nan)
    p = correct / total
    denom = 1 + z * z / total
    centre = (p + z * z / (2 * total)) / denom
    half = z * math.sqrt(p * (1 - p) / total + z * z / (4 * total * total)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass
class Result:
    """One (protocol, descriptor, model) run: per split, the true and predicted labels."""

    protocol: str
    descriptor: str
    model: str
    task: str
    splits: list = field(default_factory=list)  # dicts: name, y_true, y_pred, fit_s, predict_s, history

    @property
    def accuracies(self) -> list[float]:
        return [float(np.mean(np.asarray(s["y_true"]) == np.asarray(s["y_pred"]))) for s in self.splits]

    def summary(self) -> dict:
        acc = self.accuracies
        correct = sum(int(np.sum(np.asarray(s["y_true"]) == np.asarray(s["y_pred"]))) for s in self.splits)
        total = sum(len(s["y_true"]) for s in self.splits)
        lo, hi = wilson_interval(correct, total)
        unknown = sum(int(np.sum(np.asarray(s["y_pred"]) == UNKNOWN)) for s in self.splits)
        return {"protocol": self.protocol, "descriptor": self.descriptor, "model": self.model, "task": self.task,
                "accuracy": float(np.mean(acc)), "std": float(np.std(acc)) if len(acc) > 1 else None,
                "n_trials": len(acc), "ci95": [lo, hi], "n_test_views": total, "n_unknown": unknown,
                "fit_seconds": float(sum(s["fit_s"] for s in self.splits)),
                "predict_seconds": float(sum(s["predict_s"] for s in self.splits))}


class RunCache:
    """The finished train/test runs of an evaluation, one JSON file each in ``folder``, so that an
    evaluation stopped part-way (killed, out of time, an error in a later model) resumes where it
    stopped and gives the numbers of an uninterrupted one.

    A run is filed under a key of everything that decides its result: both stores' contents
    (:meth:`dbn3d.store.FeatureStore.fingerprint`), the split (its name and its train and test
    views), the model, the fusion, every setting, the dbn3d version and its source files (so a run
    of other code is never taken). A file whose key, format or test labels do not match, or whose
    run was edited (each file holds its run's SHA-256), is ignored with a warning and the run is
    made again.

    Parameters
    ----------
    folder : path
        Where the runs are kept (``dbn3d evaluate`` uses ``REPORT/runs``); created on the first write.
    reuse : bool, default=True
        False: make every run again (and file it), as ``dbn3d evaluate --fresh``.
    """

    FORMAT = "dbn3d-evaluation-run"

    def __init__(self, folder, *, reuse: bool = True):
        self.folder = Path(folder)
        self.reuse = reuse
        self.planned: list | None = None  # while planning: the runs to make (make_planned_runs)
        self.used: set[str] = set()
        self.reused = 0
        self._fingerprints: dict[str, str] = {}
        self._bad: set[str] = set()
        self._context: dict[str, str] = {}  # key -> the digest of its code and stores (what prune keeps)

    def key(self, train_store, test_store, split_name: str, train_idx, test_idx, **settings) -> str:
        """The key of one run: a SHA-256 hex digest."""
        from . import __version__

        def fp(store):
            folder = str(Path(store.folder).resolve())
            if folder not in self._fingerprints:
                self._fingerprints[folder] = store.fingerprint()
            return self._fingerprints[folder]

        context = {"version": __version__, "code": _code_digest(), "train": fp(train_store), "test": fp(test_store)}
        h = hashlib.sha256(json.dumps({**context, "split": split_name, "settings": settings},
                                      sort_keys=True, default=str).encode())
        for idx in (train_idx, test_idx):
            h.update(np.asarray(idx, dtype=np.int64).tobytes())
            h.update(b"|")
        key = h.hexdigest()
        self._context[key] = hashlib.sha256(json.dumps(context, sort_keys=True).encode()).hexdigest()
        return key

    def plan(self) -> None:
        """Start planning: until :func:`make_planned_runs`, the evaluation functions given this cache
        record the runs it does not hold instead of making them (and return placeholders)."""
        self.planned = []

    def _path(self, key: str) -> Path:
        return self.folder / f"{key[:32]}.json"

    def get(self, key: str, y_true) -> dict | None:
        """The run filed under ``key`` if it is there and its test labels are ``y_true``, else None."""
        path = self._path(key)
        if not self.reuse or key in self._bad or not path.exists():
            return None
        try:
            data = json.loads(path.read_text())
            ok = (isinstance(data, dict) and data.get("format") == self.FORMAT and data.get("key") == key
                  and isinstance(data.get("run"), dict) and data.get("sha256") == _digest(data["run"])
                  and data["run"].get("y_true") == list(map(str, y_true))
                  and len(data["run"].get("y_pred", ())) == len(y_true))
        except (OSError, ValueError, RecursionError):
            ok = False
        if not ok:
            self._bad.add(key)  # said once, though a planning pass and the evaluation both look
            warnings.warn(f"{path}: not a finished run of this evaluation; it is made again", Dbn3dWarning,
                          stacklevel=2)
            return None
        self.used.add(key)
        self.reused += 1
        return data["run"]

    def put(self, key: str, run: dict) -> None:
        """File ``run`` under ``key`` (atomically: a run stopped while writing leaves no file)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        run = json.loads(json.dumps(run, default=_json_number))  # as it will read back
        atomic_write_text(self._path(key), json.dumps({"format": self.FORMAT, "key": key, "sha256": _digest(run),
                                                       "context": self._context.get(key), "run": run}) + "\n")
        self.used.add(key)
        self._bad.discard(key)

    def prune(self) -> int:
        """Remove the runs that no evaluation can use again: those made by other dbn3d code or on
        stores of other contents than this evaluation's; how many. Runs of other models,
        protocols or settings on the same stores and code stay (an evaluation of fewer models
        into the same report keeps the others' runs for the next one)."""
        keep = {self._path(k).name for k in self.used}
        current = set(self._context.values())
        gone = 0
        for path in self.folder.glob("*.json") if self.folder.is_dir() else ():
            if path.name in keep:
                continue
            try:
                context = json.loads(path.read_text()).get("context")
            except (OSError, ValueError, RecursionError, AttributeError):
                context = None
            if context is None or context not in current:
                path.unlink(missing_ok=True)
                gone += 1
        return gone


@functools.cache
def _code_digest() -> str:
    """SHA-256 of dbn3d's own source files: a run made by other code (a development checkout between
    two commits has the same version number) is never taken for this code's."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _digest(run: dict) -> str:
    return hashlib.sha256(json.dumps(run, sort_keys=True).encode()).hexdigest()


def _json_number(value):
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON")


def _one_run(store_train, store_test, name, train_idx, test_idx, task, settings) -> dict:
    """One train/test run: :func:`_run_split`'s result, named."""
    return {**_run_split(store_train, train_idx, store_test, test_idx, task, settings), "name": name}


def _remote_run(key, train_folder, test_folder, name, train_idx, test_idx, task, settings):
    """A run on a Dask worker: the stores opened there (by path: they must be on a shared file
    system), one torch thread (a worker is one thread). Returns (key, run)."""
    from .store import FeatureStore

    try:  # on a Dask worker (one thread each): one torch thread, or the workers of a machine fight for its cores
        from distributed import get_worker

        get_worker()
        import torch

        torch.set_num_threads(1)
    except ValueError:  # in this process (make_planned_runs with workers=1): its threads stay as they are
        pass
    train = FeatureStore(train_folder)
    test = train if Path(test_folder) == Path(train_folder) else FeatureStore(test_folder)
    return key, _one_run(train, test, name, train_idx, test_idx, task, settings)


def _cached_run(cache, store_train, store_test, name, train_idx, test_idx, task, settings, progress):
    """The run of one split, made now or the one ``cache`` holds for the same inputs. ``progress``
    (a tqdm bar) advances by a run made, and drops a run found from its total, so that its rate and
    time left are those of the runs still to make. A cache that is planning (:meth:`RunCache.plan`)
    records the runs it does not hold instead of making them."""
    if cache is None:
        run = _one_run(store_train, store_test, name, train_idx, test_idx, task, settings)
    else:
        key = cache.key(store_train, store_test, name, train_idx, test_idx, task=task, **settings.key())
        labels = store_test.labels(task)[test_idx]
        run = cache.get(key, labels)
        if run is not None:
            if progress is not None and progress.total:
                progress.total -= 1
                progress.refresh()
            return run
        if cache.planned is not None:  # made later, in parallel (make_planned_runs)
            cache.planned.append((key, str(store_train.folder), str(store_test.folder), name, train_idx, test_idx,
                                  task, settings))
            return {"y_true": labels.tolist(), "y_pred": labels.tolist(), "name": name, "planned": True}
        run = _one_run(store_train, store_test, name, train_idx, test_idx, task, settings)
        cache.put(key, run)
    if progress is not None:
        progress.update(1)
    return run


def make_planned_runs(cache: RunCache, *, workers: int = 1, scheduler: str | None = None, progress=None) -> int:
    """Make the runs a planning ``cache`` recorded (:meth:`RunCache.plan`), on ``workers`` local Dask
    processes or at ``scheduler``, filing each as it completes (a stopped evaluation keeps them);
    afterwards the same evaluation calls find every run in the cache. Returns how many were made."""
    from ._parallel import run_tasks

    tasks, cache.planned = cache.planned or [], None
    for key, run in run_tasks(_remote_run, tasks, workers=workers, scheduler=scheduler):
        cache.put(key, run)
        if progress is not None:
            progress.update(1)
    return len(tasks)


def descriptor_label(store, fusion: str) -> str:
    """How a result names its features: ``cshot``, ``colour-shape`` or ``cshot + colour-shape``."""
    local, whole = store.features["descriptor"], store.features.get("global_descriptor")
    if fusion != "local" and not whole:
        raise ValueError(f"{store.folder}: fusion={fusion!r} needs global descriptors; this store has none "
                         "(extract it again with dbn3d >= 0.2)")
    return {"local": local, "global": whole, "fused": f"{local} + {whole}"}[fusion]




def default_local_part(model_name: str) -> str:
    """The keypoint-descriptor columns a registered model reads unless told: the Recognizer's choice
    (``"auto"``) for the default model, ``"whole"`` descriptors for every other, as in the paper's
    pipeline (each part would cost it one more validation fit). ``dbn3d evaluate`` and ``dbn3d train``
    both follow it, so that a trained model is the one its evaluation measured."""
    return "auto" if model_name == DEFAULT_MODEL else "whole"


@dataclass(frozen=True, kw_only=True)
class RunSettings:
    """Every setting of one train/test run: what :func:`_run_split` trains with, and (by
    :meth:`key`) what the run cache files it under. None: the Recognizer's default, which the
    dbn3d version in the cache key pins; ``local_part`` None: :func:`default_local_part`."""

    model: str
    seed: int = 0
    max_descriptors_per_view: int | None = None
    quick: bool = False
    max_descriptors: int | None = 5000
    protocol: str | None = None
    fusion: str = "local"
    proba_floor: float | None = None
    local_part: str | None = None
    global_smoothing: float | None = None

    @property
    def part(self) -> str:
        """The keypoint columns the model reads: ``local_part``, or the model's default."""
        return self.local_part or default_local_part(self.model)

    def key(self) -> dict:
        return {**asdict(self), "local_part": self.part}


def _run_split(store_train, train_idx, store_test, test_idx, task, st: RunSettings):
    labels_train = store_train.labels(task)[train_idx]
    labels_test = store_test.labels(task)[test_idx]
    classifier = None if st.fusion == "global" else make_model(st.model, seed=st.seed, quick=st.quick)
    rec = Recognizer(descriptor=store_train.features["descriptor"], classifier=classifier, fusion=st.fusion,
                     local_part=None if st.part == "whole" else st.part,
                     global_descriptor=store_train.features.get("global_descriptor") or "colour-shape",
                     max_descriptors_per_view=st.max_descriptors_per_view, max_descriptors=st.max_descriptors,
                     random_state=st.seed,
                     **({} if st.proba_floor is None else {"proba_floor": st.proba_floor}),
                     **({} if st.global_smoothing is None else {"global_smoothing": st.global_smoothing}))
    # early stopping and the fusion weight hold out data by the protocol's rule, from the training views only
    groups = validation_groups(st.protocol, store_train.views, train_idx) if st.protocol else None
    # the Recognizer would refuse too, without naming the store or the protocol
    check_training_classes(labels_train, task=task,
                           where=f"{store_train.folder} (the training part of {st.protocol or 'the split'})")
    t = time.perf_counter()
    rec.fit_descriptors(store_train.per_view(train_idx), labels_train, groups=groups,
                        global_descriptors=store_train.globals(train_idx) if st.fusion != "local" else None)
    fit_s = time.perf_counter() - t
    t = time.perf_counter()
    G = store_test.globals(test_idx) if st.fusion != "local" else None
    pred = [p.label for p in predictions(rec, rec.proba_from_descriptors(store_test.per_view(test_idx), G),
                                         global_descriptors=G)]
    predict_s = time.perf_counter() - t
    history = getattr(getattr(rec, "classifier_", None), "history_", None)
    return {"y_true": labels_test.tolist(), "y_pred": [str(p) for p in pred], "fit_s": fit_s, "predict_s": predict_s,
            "fusion_weight": getattr(rec, "fusion_weight_", None),
            "global_part": getattr(rec, "global_part_", None), "local_part": getattr(rec, "local_part_", None),
            "history": history, "n_train_views": len(train_idx), "n_train_descriptors": rec.n_descriptors_fit_}


def check_protocol(store, protocol: str, *, seed=0, trials=None, n_trials=3, test_store=None) -> None:
    """ValueError naming the store and the split when one of ``protocol``'s splits of ``store`` cannot
    measure anything (:func:`dbn3d.protocols.check_split`; ``cross-style``: :func:`check_cross` with
    ``test_store``): ``dbn3d evaluate`` checks every protocol it was given before the first fit."""
    if protocol == "cross-style":
        if test_store is not None:
            check_cross(store, test_store)
        return
    for split in make_splits(protocol, store.views, seed=seed, trials=trials, n_trials=n_trials):
        check_split(split, store.views, where=str(store.folder))


def check_cross(train_store, test_store, task: str = "category") -> None:
    """ValueError naming both stores when they were extracted with other feature settings (a
    model of one reads other numbers than the other holds), or when ``test_store`` holds views of
    a class (``task``) that ``train_store`` has no view of: every one of them would be wrong,
    whatever the model."""
    a, b = getattr(train_store, "features", None), getattr(test_store, "features", None)
    if a is not None and b is not None and a != b:
        differ = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        shown = ", ".join(f"{k} {a.get(k)!r} / {b.get(k)!r}" for k in differ)
        raise ValueError(f"{test_store.folder} (the test store of cross-style) was extracted with other feature "
                         f"settings than {train_store.folder}: {shown}; extract both alike")
    unseen = sorted(set(test_store.labels(task)) - set(train_store.labels(task)))
    if unseen:
        raise ValueError(f"{test_store.folder} (the test store of cross-style): {len(unseen)} "
                         f"{class_noun(task, len(unseen))} without any view in {train_store.folder} "
                         f"({shown_names(unseen)})")


def n_splits(store, protocol: str, *, seed=0, trials=None, n_trials=3) -> int:
    """How many train/test runs ``evaluate_protocol`` makes (for a progress bar's total)."""
    if protocol == "cross-style":
        return 1
    return len(make_splits(protocol, store.views, seed=seed, trials=trials, n_trials=n_trials))


def evaluate_protocol(store, protocol: str, model: str, *, seed=0, max_descriptors_per_view=None, max_descriptors=5000,
                      quick=False, trials=None, n_trials=3, progress=None, fusion="local", proba_floor=None,
                      local_part=None, global_smoothing=None, cache: RunCache | None = None) -> Result:
    """Train and test ``model`` under ``protocol`` on one feature store.

    ``progress``: a tqdm bar, advanced by one per split and labelled with the protocol, model
    and trial that runs. ``fusion``: the Recognizer's (``"global"`` ignores ``model``: the
    view-level classifier decides alone). ``proba_floor``: the Recognizer's (None: its default).
    ``local_part``: the keypoint columns the model reads, ``"auto"``, ``"whole"`` or a part name
    (None: :func:`default_local_part`). ``global_smoothing``: the Recognizer's (None: its default).
    ``cache``: a :class:`RunCache`; a split it holds a run of is not trained again.
    """
    splits = make_splits(protocol, store.views, seed=seed, trials=trials, n_trials=n_trials)
    for split in splits:
        check_split(split, store.views, where=str(store.folder))
    model = GLOBAL_MODEL if fusion == "global" else model
    result = Result(protocol, descriptor_label(store, fusion), model, splits[0].task)
    settings = RunSettings(model=model, seed=seed, max_descriptors_per_view=max_descriptors_per_view, quick=quick,
                           max_descriptors=max_descriptors, protocol=protocol, fusion=fusion, proba_floor=proba_floor,
                           local_part=local_part, global_smoothing=global_smoothing)
    for k, split in enumerate(splits):
        if progress is not None:
            progress.set_description(f"{protocol} {model} {k + 1}/{len(splits)}")
        result.splits.append(_cached_run(cache, store, store, split.name, split.train, split.test, split.task,
                                         settings, progress))
    return result


def evaluate_cross(train_store, test_store, model: str, *, task="category", seed=0, max_descriptors_per_view=None,
                   max_descriptors=5000, quick=False, progress=None, fusion="local", proba_floor=None,
                   local_part=None, global_smoothing=None, cache: RunCache | None = None) -> Result:
    """``cross-style``: train on one dataset, test on another (the paper's Table 5); the settings as
    :func:`evaluate_protocol`'s."""
    check_cross(train_store, test_store, task)
    model = GLOBAL_MODEL if fusion == "global" else model
    result = Result("cross-style", descriptor_label(train_store, fusion), model, task)
    if progress is not None:
        progress.set_description(f"cross-style {model}")
    train_idx, test_idx = np.arange(len(train_store)), np.arange(len(test_store))
    settings = RunSettings(model=model, seed=seed, max_descriptors_per_view=max_descriptors_per_view, quick=quick,
                           max_descriptors=max_descriptors, protocol="cross-style", fusion=fusion,
                           proba_floor=proba_floor, local_part=local_part, global_smoothing=global_smoothing)
    result.splits.append(_cached_run(cache, train_store, test_store, "cross-style", train_idx, test_idx, task,
                                     settings, progress))
    return result



def evaluate_all(store, protocols, models, fusions, *, folder, test_store=None, trials=None, n_trials=3, seed=0,
                 max_descriptors_per_view=None, max_descriptors=5000, proba_floor=None, local_part=None,
                 global_smoothing=None, reuse=True, workers=1, scheduler=None, progress=True,
                 on_result=None) -> tuple[list[Result], RunCache]:
    """Every protocol x fusion x model (``"global"`` fusion: the view-level classifier alone, once),
    each train/test run kept in ``folder`` (a :class:`RunCache`), so a stopped evaluation resumes
    where it stopped and runs of an earlier one are reused (``reuse=False``: all made again).

    The runs the cache lacks are planned first; with ``workers > 1`` or a ``scheduler`` they are
    made on Dask workers (:func:`make_planned_runs`), then every result is read back in order.
    ``on_result(result, bar)`` is called as each :class:`Result` is complete (``bar.write`` prints
    around the progress bar); ``progress``: bars on stderr (the count of reused runs is said
    on stderr either way). Returns the results and the cache (its ``reused`` and
    ``used`` say what was kept; :meth:`RunCache.prune` removes runs of other code or stores).
    """
    import sys

    from tqdm.auto import tqdm

    def runs():
        return [(p, fu, m) for p in protocols for fu in fusions for m in (models if fu != "global" else [None])]

    common = dict(seed=seed, max_descriptors_per_view=max_descriptors_per_view, max_descriptors=max_descriptors,
                  proba_floor=proba_floor, local_part=local_part, global_smoothing=global_smoothing)

    def run(protocol, fusion, model, bar):
        if protocol == "cross-style":
            return evaluate_cross(store, test_store, model, fusion=fusion, progress=bar, cache=cache, **common)
        return evaluate_protocol(store, protocol, model, trials=trials, n_trials=n_trials, fusion=fusion,
                                 progress=bar, cache=cache, **common)

    total = sum(1 if fu == "global" else len(models) for fu in fusions) * sum(
        n_splits(store, p, seed=seed, trials=trials, n_trials=n_trials) for p in protocols)
    cache = RunCache(folder, reuse=reuse)
    cache.plan()  # which runs are kept already (said now, not at the end), and which are to make
    for protocol, fusion, model in runs():
        run(protocol, fusion, model, None)
    reused, left = cache.reused, len(cache.planned)
    if reused:  # said also with progress off: the report will count them too
        print(f"resuming: {reused} of {reused + left} runs are kept in {cache.folder}", file=sys.stderr)
    parallel = workers > 1 or scheduler is not None
    if parallel:  # the runs the cache lacks, made on Dask workers and filed; the loop below then finds them all
        bar = tqdm(total=left, unit="run", desc=f"runs on {scheduler or f'{workers} workers'}", file=sys.stderr,
                   disable=not progress, dynamic_ncols=True)
        make_planned_runs(cache, workers=workers, scheduler=scheduler, progress=bar)
        bar.close()
    cache.planned = None
    # no bar when every run is kept (it showed "0run" while the report was written)
    bar = tqdm(total=total, unit="run", file=sys.stderr, disable=not progress or parallel or not left,
               dynamic_ncols=True)
    results = []
    for protocol, fusion, model in runs():
        results.append(run(protocol, fusion, model, bar))
        if on_result is not None:
            on_result(results[-1], bar)
    bar.close()
    cache.reused = reused  # the loop found them again (and the runs made on workers): count those of the start
    return results, cache


from .report import PUBLISHED, class_table, write_report  # noqa: E402  (re-exported; the report reads Result)
