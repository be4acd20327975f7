"""How a fused Recognizer weighs its two experts: the weighted product of their posteriors, and the
choice of the weight, the classifier settings and the descriptor parts on held-out training views."""

from __future__ import annotations

import sys
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from .errors import Dbn3dWarning
from .openset import class_ranges, fit_aspect_margin, fit_size_margin, silhouettes

__all__ = ["fuse_log_posteriors", "choose_weight", "select_on_held_out", "Candidate", "FEW_SHOT_FUSION_WEIGHT",
           "UNKNOWN_QUANTILE", "CASCADE_CONFIDENCE", "cascade_proba", "calibrate"]

# unknown_threshold="auto" rejects this fraction of the held-out training views of known classes
UNKNOWN_QUANTILE = 0.05
# the keypoints' weight of a fused model fitted on too few views to choose one on held-out views
FEW_SHOT_FUSION_WEIGHT = 0.5
# cascade_proba: a view whose whole-view posterior reaches this is answered without its keypoints
# (docs/scenes.md, "Speed", measures the choice on real views)
CASCADE_CONFIDENCE = 0.95


def fuse_log_posteriors(log_local, log_global, w, global_smoothing=0.0) -> np.ndarray:
    """The fused Recognizer's rule: a weighted product of two experts' posteriors.

    ``p(c | view) ∝ p_local(c)^w · p_global'(c)^(1 - w)``, with the whole view's posterior
    mixed with the uniform one first, ``p_global' = (1 - s) p_global + s / K``
    (``s = global_smoothing``), so that it cannot veto a class the keypoints are sure of.

    Parameters
    ----------
    log_local, log_global : ndarray of shape (n_views, n_classes)
        The two experts' log-posteriors; a NaN row where an expert has no evidence (the other
        then decides alone, with its own posterior).
    w : float in [0, 1]
        The keypoints' weight (``Recognizer.fusion_weight_``).
    global_smoothing : float in [0, 1), default=0.0
        ``s`` above (``Recognizer.global_smoothing``).

    Returns
    -------
    ndarray of shape (n_views, n_classes)
        Renormalised posteriors; NaN rows where neither expert has evidence.
    """
    w, s = float(w), float(global_smoothing)
    miss_l, miss_g = np.isnan(log_local).any(axis=1), np.isnan(log_global).any(axis=1)
    log_mixed = log_global if s == 0.0 else np.log((1.0 - s) * np.exp(log_global) + s / log_global.shape[1])
    logp = w * np.nan_to_num(log_local) + (1.0 - w) * np.nan_to_num(log_mixed)
    logp[miss_l & ~miss_g] = log_global[miss_l & ~miss_g]
    logp[miss_g & ~miss_l] = log_local[miss_g & ~miss_l]
    logp[miss_l & miss_g] = np.nan
    ok = ~(miss_l & miss_g)
    out = np.full_like(logp, np.nan)
    z = logp[ok] - logp[ok].max(axis=1, keepdims=True)
    out[ok] = np.exp(z) / np.exp(z).sum(axis=1, keepdims=True)
    return out


def cascade_proba(model, clouds, confidence: float | None = CASCADE_CONFIDENCE, *, seconds: dict | None = None,
                  known: dict | None = None):
    """Posteriors of ``clouds`` by a fitted Recognizer, its whole-view expert first.

    A fused ``model`` describes every view by its whole-view descriptor alone (no normals, no
    keypoints for a descriptor that needs none: about 1 ms an object) and answers a view whose
    whole-view posterior, temperature-scaled as the model answers any view without keypoints,
    reaches ``confidence``. Only the other views have their keypoints and local descriptors
    computed and are fused as :meth:`~dbn3d.Recognizer.proba_from_descriptors` fuses every view.
    Detecting keypoints is most of a view's cost; a fused model whose keypoint weight is small
    rarely changes an answer its whole view is sure of. ``confidence=None``, or a model that is not
    fused: every view is described in full, the posteriors those of ``model.predict_proba``.

    Parameters
    ----------
    model : Recognizer
    clouds : list of PointCloud
    confidence : float in [0, 1] or None
        0: the whole view answers every view it can describe.
    seconds : dict, optional
        Receives ``describe`` and ``classify`` (seconds, summed over both passes).
    known : dict of int to Description, optional
        Local descriptors already computed for some views (the same object in an earlier frame
        of a still camera, :class:`dbn3d.tracking.Tracker`): a view the whole view is unsure of
        is fused from these and its fresh whole-view descriptor instead of being described
        again (its Description's ``reused``). Used only where the cascade runs (a fused model, a
        confidence).

    Returns
    -------
    proba : ndarray of shape (n_views, n_classes)
        NaN rows for views that cannot be classified.
    descriptions : list of Description
        The whole-view-only description of each view answered by its whole view.
    keypoints : ndarray of shape (n_views,), bool
        Whether each view's keypoints were consulted.
    """
    import time

    if confidence is not None and not (isinstance(confidence, (int, float)) and 0 <= confidence <= 1):
        raise ValueError(f"cascade confidence must be None or a number in [0, 1], got {confidence!r}")
    seconds = {} if seconds is None else seconds
    fused = getattr(model, "fusion", "local") == "fused"
    n = len(clouds)
    t = time.perf_counter()
    first = [model.describe(c, local=not fused or confidence is None) for c in clouds]
    seconds["describe"] = time.perf_counter() - t
    t = time.perf_counter()
    whole = np.stack([d.global_descriptor for d in first]) if n and model.fusion != "local" else None
    proba = (model.proba_from_descriptors([d.descriptors for d in first], whole) if n
             else np.zeros((0, len(model.classes_))))
    seconds["classify"] = time.perf_counter() - t
    keypoints = np.full(n, model.fusion != "global")
    if not fused or confidence is None or not n:
        return proba, first, keypoints
    unsure = ~(np.nan_to_num(proba, nan=0.0).max(axis=1) >= confidence)
    known = known or {}

    def lent(i):  # this view's whole view, an earlier view's local descriptors
        k = known[i]
        return replace(first[i], descriptors=k.descriptors, n_keypoints=k.n_keypoints, n_nan=k.n_nan,
                       reason=k.reason, reused=True)

    t = time.perf_counter()
    full = {i: lent(i) if i in known else model.describe(clouds[i]) for i in np.flatnonzero(unsure)}
    seconds["describe"] += time.perf_counter() - t
    if full:
        t = time.perf_counter()
        idx = sorted(full)
        proba[idx] = model.proba_from_descriptors([full[i].descriptors for i in idx],
                                                  np.stack([full[i].global_descriptor for i in idx]))
        seconds["classify"] += time.perf_counter() - t
    keypoints[:] = unsure
    return proba, [full.get(i, first[i]) for i in range(n)], keypoints


class Candidate(NamedTuple):
    """One (settings, keypoint part, weight, whole-view part) of :func:`select_on_held_out`, scored
    on the validation views."""

    accuracy: float
    log_likelihood: float
    params: dict
    local_part: str | None
    weight: float
    global_part: str | None
    global_rank: int  # the whole-view part's place in the candidates (0: the whole descriptor)
    posteriors: np.ndarray  # (validation views with evidence, K) fused posteriors
    truth: np.ndarray  # their true class columns
    views: np.ndarray  # their rows among the validation views


def choose_weight(candidates: list[Candidate], best: Candidate, n_validation: int) -> Candidate:
    """The fusion weight's rule, given every candidate scored on ``n_validation`` held-out views
    and ``best``, the most accurate (ties: the likelihood). Among the candidates of ``best``'s
    classifier settings and keypoint part: the smallest keypoint weight whose accuracy is within
    one binomial standard error of the best and at least that of the better expert alone (weight 0
    or 1); the most accurate, most likely, first whole-view part at that weight. When every weight
    is as accurate (often all 100 %: views of the training objects themselves, when a class has one
    group) the split says nothing about the weight, and ``best`` (the likelihood's) stands."""
    same = [c for c in candidates if c.params == best.params and c.local_part == best.local_part]
    if len({c.accuracy for c in same}) <= 1:
        return best
    se = np.sqrt(best.accuracy * (1 - best.accuracy) / max(n_validation, 1))
    # no worse than the better expert alone: a mixture the held-out views put below it is not taken
    alone = max(c.accuracy for c in same if c.weight in (0.0, 1.0))
    return min((c for c in same if c.accuracy >= max(best.accuracy - se, alone) - 1e-12),
               key=lambda c: (c.weight, -c.accuracy, -c.log_likelihood, c.global_rank))


def select_on_held_out(model, per_view, labels, groups, G, grid, weight, lparts=(None,), gparts=(None,),
                       progress=False, *, base) -> tuple[dict, float, str | None, str | None]:
    """(classifier settings, local weight, keypoint-descriptor part, whole-view part) chosen on
    a validation split of the training views: one whole group of each class held out
    (:func:`dbn3d.learn.holdout_split`).

    The settings and the keypoint part (each pair a fit of the local classifier) are those of
    the best view accuracy (ties: mean log-likelihood of the true class); the weight and the
    whole-view part follow :func:`choose_weight`: the one-standard-error rule (Hastie, Tibshirani
    and Friedman, *The Elements of Statistical Learning*, 7.10), leaning to the whole-view expert
    (22-172 numbers a view, against 1344 a keypoint) as far as the validation views cannot tell
    it from the best and never below the better expert alone. The likelihood alone picks the
    sharpest, most local mixture, which over-trusts the keypoints on views unlike the training
    ones (docs/shipped-model.md). Also sets ``model.selection_`` (the table of candidates and
    the choice), the temperature and the calibrated open-set threshold."""
    from sklearn.base import clone

    from .learn import holdout_split

    fixed_w = None if weight == "auto" else float(weight)
    no_choice = grid[0], FEW_SHOT_FUSION_WEIGHT if fixed_w is None else float(fixed_w), lparts[0], gparts[0]
    try:
        inner, held = holdout_split(labels, groups, rng=np.random.default_rng(model.random_state))
    except ValueError as exc:  # one or two views a class: nothing to validate on
        import warnings

        warnings.warn(f"{exc}: nothing chosen on held-out views; the recognizer uses fixed settings "
                      f"(keypoint weight {no_choice[1]:g}, keypoint part {no_choice[2] or 'whole'}, "
                      f"whole-view part {no_choice[3] or 'whole'}, the classifier's defaults, "
                      f"no open-set threshold calibrated)", Dbn3dWarning, stacklevel=4)
        return no_choice
    if len(np.unique(labels[inner])) != len(model.classes_):
        return no_choice  # a class would be missing: no choice
    sub_views = [per_view[i] for i in inner]
    sub_groups = None if groups is None else np.asarray(groups)[inner]
    truth = np.searchsorted(model.classes_, labels[held])
    log_gs = {None: None}
    if model.fusion != "local":
        log_gs = {}
        for part in gparts:
            sub = clone(model)
            sub.classes_, sub.global_part_ = model.classes_, part
            sub.global_classifier_ = model._fit_global(G[inner], labels[inner], part)
            log_gs[part] = np.log(np.clip(sub._global_proba(G[held]), 1e-12, 1.0))
    weights = np.linspace(0.0, 1.0, 11) if fixed_w is None else [float(fixed_w)]
    table, candidates, best = [], [], None
    settings = [(params, lpart) for params in (grid if model.fusion != "global" else [grid[0]]) for lpart in lparts]
    for params, lpart in settings:
        log_l = None
        if model.fusion != "global":
            sub = clone(model).set_params(fusion="local", classifier_grid=None, unknown_threshold=None,
                                         calibration=None, local_part=lpart, classifier=clone(base).set_params(**params))
            if progress:
                part = f", {lpart} part" if lpart else ""
                print(f"[Recognizer] validation fit {params or 'default'}{part} on {len(inner)} of the "
                      f"{len(labels)} training views", file=sys.stderr)
            sub.fit_descriptors(sub_views, labels[inner], groups=sub_groups, progress=progress)
            if not np.array_equal(sub.classes_, model.classes_):
                continue
            log_l = np.log(np.clip(sub._local_proba([per_view[i] for i in held]), 1e-12, 1.0))
        for rank, (part, log_g) in enumerate(log_gs.items()):
            for w in weights:
                if log_l is not None and log_g is not None:
                    fused = fuse_log_posteriors(log_l, log_g, w, model.global_smoothing)
                else:  # one expert: its own posterior
                    one = log_l if log_l is not None else log_g
                    fused = fuse_log_posteriors(one, one, w)
                ok = ~np.isnan(fused).any(axis=1)
                acc = float(np.mean(fused[ok].argmax(1) == truth[ok])) if ok.any() else 0.0
                ll = float(np.mean(np.log(np.clip(fused[ok, truth[ok]], 1e-12, 1.0)))) if ok.any() else -np.inf
                table.append({"params": params, "local_part": lpart, "weight": float(w), "global_part": part,
                              "accuracy": acc})
                candidates.append(Candidate(acc, ll, params, lpart, float(w), part, rank, fused[ok], truth[ok],
                                            np.flatnonzero(ok)))
                if best is None or (acc, ll) > (best.accuracy, best.log_likelihood):
                    best = candidates[-1]
    if best is None:
        return no_choice
    best = choose_weight(candidates, best, len(held))
    model.selection_ = {"n_validation_views": int(len(held)),
                       "chosen": {"params": best.params, "weight": best.weight, "local_part": best.local_part,
                                  "global_part": best.global_part, "accuracy": best.accuracy},
                       "table": table}
    held_sizes = silhouettes(model, None if G is None else G[held])
    smallest, aspects = class_ranges(None if held_sizes is None else silhouettes(model, G[inner]), labels[inner],
                                     model.classes_)
    model.selection_["chosen"].update(calibrate(
        model, best.posteriors, best.truth, sizes=None if held_sizes is None else held_sizes[best.views],
        smallest=smallest, aspects=aspects))
    return best.params, best.weight, best.local_part, best.global_part


def calibrate(model, posteriors: np.ndarray, truth: np.ndarray, *, sizes=None, smallest=None, aspects=None) -> dict:
    """Fit ``model``'s temperature (when its ``calibration`` is ``"temperature"``) and its open-set
    threshold on held-out views: their posteriors before any temperature, (n, K), and the column
    of their true class, (n,). The threshold is the :data:`UNKNOWN_QUANTILE` quantile of the
    (scaled) highest posterior, kept as ``calibrated_threshold_`` and applied when
    ``unknown_threshold="auto"``. With the views' silhouettes (``sizes``, (n, 2)) and the smallest
    training view of each class of the model they were held out from (``smallest``, (K, 2)), also
    the size margin (:func:`dbn3d.openset.fit_size_margin`, the same quantile), and with each class's
    range of proportions (``aspects``, (K, 2)) the aspect margin (:func:`dbn3d.openset.fit_aspect_margin`).
    Returns what it set."""
    from .learn.proba import apply_temperature, fit_temperature

    said = {}
    confidence = posteriors.max(axis=1) if len(posteriors) else np.zeros(0)
    if getattr(model, "calibration", None) == "temperature" and len(truth) >= 2:
        model.temperature_ = said["temperature"] = fit_temperature(posteriors, truth)
        confidence = apply_temperature(posteriors, model.temperature_).max(axis=1)
    if len(confidence):  # the open-set threshold, kept with the model even when not applied
        model.calibrated_threshold_ = said["unknown_threshold"] = float(np.quantile(confidence, UNKNOWN_QUANTILE))
        if model.unknown_threshold == "auto":
            model.unknown_threshold_ = model.calibrated_threshold_
    margin = fit_size_margin(smallest, sizes, truth, UNKNOWN_QUANTILE)
    if margin is not None:
        model.size_margin_ = said["size_margin"] = margin
    margin = fit_aspect_margin(aspects, sizes, truth, UNKNOWN_QUANTILE)
    if margin is not None:
        model.aspect_margin_ = said["aspect_margin"] = margin
    return said
