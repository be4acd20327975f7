"""The recognition pipeline: a cloud in, a label and a confidence out.

Per cloud: (optional preprocessing) -> normals -> keypoints -> descriptors (NaN rows dropped
and counted) -> the classifier scores every keypoint descriptor -> the view's class from the
keypoints' posteriors. ``aggregate="global"`` instead describes each view by one descriptor at
its centroid, with a radius covering the object (the other reading of the paper's "input layer =
size of the descriptor").

Defaults (metres) are for Kinect object views at 0.6-1.0 m: normals over 1 cm, SIFT on the
RGB luma from 3 mm (4 octaves, 3 scales, contrast 0.005, the configuration checked against PCL
on the real food-bag view), SHOT support 5 cm. ``benchmarks/sweep_defaults.py`` measures the
choice (see the README).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from .cloud import PointCloud
from .errors import Dbn3dError
from .features import CSHOT_LENGTH, SHOT_LENGTH, cshot, shot
from .filters import remove_nan, voxel_grid
from .io._atomic import atomic_write_text
from .keypoints import sift_keypoints, uniform_keypoints, voxel_keypoints
from .normals import estimate_normals
from .search import RadiusSearch

__all__ = ["Recognizer", "Description", "describe", "UNKNOWN", "DEFAULT_SIFT", "PipelineFormatError"]

UNKNOWN = "unknown"
DEFAULT_SIFT = {"min_scale": 0.003, "n_octaves": 4, "n_scales_per_octave": 3, "min_contrast": 0.005}
DEFAULT_SUPPORT_RADIUS = 0.05  # metres; benchmarks/sweep_defaults.py and the README say why
DEFAULT_LEAF = 0.01
MIN_POINTS = 30
PIPELINE_VERSION = 1


class PipelineFormatError(Dbn3dError, ValueError):
    """A saved Recognizer or feature store is from another version or has missing parts."""


@dataclass
class Description:
    """The descriptors of one view and what it took to compute them."""

    descriptors: np.ndarray  # (n_valid, D) float32
    n_points: int = 0
    n_keypoints: int = 0  # detected, before NaN rows were dropped
    n_nan: int = 0
    seconds: dict = field(default_factory=dict)


def _descriptor_length(descriptor: str) -> int:
    if descriptor not in ("shot", "cshot"):
        raise ValueError(f"descriptor must be 'shot' or 'cshot', got {descriptor!r}")
    return SHOT_LENGTH if descriptor == "shot" else CSHOT_LENGTH


def describe(cloud: PointCloud, *, keypoints: str = "sift", descriptor: str = "cshot",
             support_radius: float = DEFAULT_SUPPORT_RADIUS, normal_radius: float = 0.01, keypoint_params: dict | None = None, aggregate: str = "mean_log_proba",
             preprocess: float | None = None) -> Description:
    """Keypoints and descriptors of one cloud (the feature half of :class:`Recognizer`).

    ``preprocess`` is an optional voxel-grid leaf (metres) applied first.
    """
    import warnings

    length = _descriptor_length(descriptor)
    seconds = {}
    t0 = time.perf_counter()
    cloud = remove_nan(cloud)
    if preprocess:
        cloud = voxel_grid(cloud, float(preprocess))
    if descriptor == "cshot" and not cloud.has_color:
        raise ValueError("descriptor='cshot' needs colour; this cloud has none (use descriptor='shot')")
    n_points = len(cloud)
    if n_points < MIN_POINTS:
        return Description(np.empty((0, length), np.float32), n_points, 0, 0, {"total": time.perf_counter() - t0})
    # one grid for normals and descriptors: cells of the smaller radius, rings reach the larger
    search = RadiusSearch(cloud.xyz, min(normal_radius, support_radius))
    t = time.perf_counter()
    normals = cloud.normals if cloud.normals is not None else estimate_normals(cloud, normal_radius, search=search)[0]
    seconds["normals"] = time.perf_counter() - t
    t = time.perf_counter()
    radius = support_radius
    if aggregate == "global":
        centre = cloud.xyz.mean(axis=0, dtype=np.float64)
        kps = centre[None].astype(np.float32)
        radius = float(np.linalg.norm(cloud.xyz - centre, axis=1).max()) * 1.01 + 1e-6
        search = RadiusSearch(cloud.xyz, radius)
    elif keypoints == "sift":
        params = {**DEFAULT_SIFT, **(keypoint_params or {})}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # too small for an octave: zero keypoints, handled below
            kps = sift_keypoints(cloud, **params)[:, :3]
    elif keypoints == "uniform":
        kps = uniform_keypoints(cloud, float((keypoint_params or {}).get("leaf", DEFAULT_LEAF)))
    elif keypoints == "voxel":
        kps = voxel_keypoints(cloud, float((keypoint_params or {}).get("leaf", DEFAULT_LEAF)))
    else:
        raise ValueError(f"keypoints must be 'sift', 'uniform' or 'voxel', got {keypoints!r}")
    seconds["keypoints"] = time.perf_counter() - t
    t = time.perf_counter()
    fn = shot if descriptor == "shot" else cshot
    desc = fn(cloud, kps, radius, normals=normals, search=search)
    seconds["descriptors"] = time.perf_counter() - t
    ok = ~np.isnan(desc).any(axis=1)
    seconds["total"] = time.perf_counter() - t0
    return Description(np.ascontiguousarray(desc[ok]), n_points, len(kps), int((~ok).sum()), seconds)


class Recognizer(ClassifierMixin, BaseEstimator):
    """Recognise objects from their point clouds: keypoints, descriptors and a classifier.

    Parameters
    ----------
    keypoints : {"sift", "uniform", "voxel"}, default="sift"
    descriptor : {"cshot", "shot"}, default="cshot"
    support_radius : float, default=0.05
        Descriptor (and reference frame) radius, metres.
    normal_radius : float, default=0.01
    keypoint_params : dict, optional
        SIFT parameters (``min_scale``, ``n_octaves``, ``n_scales_per_octave``, ``min_contrast``)
        or ``{"leaf": ...}`` for uniform / voxel keypoints.
    classifier : estimator, optional
        Any scikit-learn classifier with ``predict_proba``; default ``DBNClassifier.paper()``.
    aggregate : {"mean_log_proba", "vote", "global"}, default="mean_log_proba"
        How a view's keypoints decide its class. ``"mean_log_proba"``: the naive-Bayes product
        of the keypoints' posteriors with the training prior of *descriptors* divided out,
        ``log p(c | view) = mean_i log p(c | x_i) - log prior(c)`` (up to a constant): without
        the correction, classes whose views give many keypoints (a textured food bag) win the
        views that give few. ``"vote"``: the majority of the keypoints' classes.
        ``"global"``: one descriptor per view (see :func:`describe`).
    preprocess : float, optional
        Voxel-grid leaf applied to every cloud first.
    max_descriptors_per_view : int, optional
        Training uses at most this many (random, seeded) descriptors of each view.
    max_descriptors : int, optional
        A budget for the whole training set: at most ``ceil(max_descriptors / n_views)``
        descriptors of each training view (and at most ``max_descriptors_per_view``). A fixed
        budget keeps the training cost, and the training-set size, the same across protocols
        whose training views number 120 or 720.
    random_state : int, optional

    Attributes
    ----------
    classes_ : ndarray
    classifier_ : the fitted classifier
    n_unknown_fit_ : int
        Training views without any descriptor (left out of training, counted here).
    descriptor_prior_ : ndarray of shape (n_classes,)
        Fraction of the training descriptors of each class (divided out by ``mean_log_proba``).

    Notes
    -----
    A view with fewer than 30 points or without a valid descriptor cannot be classified:
    :meth:`predict` answers ``"unknown"`` (:data:`UNKNOWN`) for it and :meth:`predict_proba`
    gives a row of NaN.
    """

    def __init__(self, *, keypoints="sift", descriptor="cshot", support_radius=DEFAULT_SUPPORT_RADIUS,
                 normal_radius=0.01, keypoint_params=None, classifier=None, aggregate="mean_log_proba", preprocess=None,
                 max_descriptors_per_view=None, max_descriptors=None, random_state=None):
        self.keypoints = keypoints
        self.descriptor = descriptor
        self.support_radius = support_radius
        self.normal_radius = normal_radius
        self.keypoint_params = keypoint_params
        self.classifier = classifier
        self.aggregate = aggregate
        self.preprocess = preprocess
        self.max_descriptors_per_view = max_descriptors_per_view
        self.max_descriptors = max_descriptors
        self.random_state = random_state

    # ---------------------------------------------------------------- features
    def feature_params(self) -> dict:
        """The parameters that determine the descriptors (what a feature store records)."""
        return {"keypoints": self.keypoints, "descriptor": self.descriptor,
                "support_radius": float(self.support_radius), "normal_radius": float(self.normal_radius),
                "keypoint_params": self.keypoint_params, "aggregate": "global" if self.aggregate == "global" else "local",
                "preprocess": self.preprocess}

    def describe(self, cloud: PointCloud) -> Description:
        """The descriptors of one cloud with this recognizer's parameters."""
        if self.aggregate not in ("mean_log_proba", "vote", "global"):
            raise ValueError(f"aggregate must be 'mean_log_proba', 'vote' or 'global', got {self.aggregate!r}")
        return describe(cloud, keypoints=self.keypoints, descriptor=self.descriptor,
                        support_radius=self.support_radius, normal_radius=self.normal_radius,
                        keypoint_params=self.keypoint_params, aggregate=self.aggregate, preprocess=self.preprocess)

    def _describe_all(self, clouds, progress=False):
        from tqdm.auto import tqdm

        return [self.describe(c) for c in tqdm(clouds, desc="describing", unit="view", disable=not progress)]

    # ---------------------------------------------------------------- training
    def fit(self, clouds, labels, *, progress=False):
        """Describe every cloud and train the classifier on all their descriptors."""
        labels = np.asarray(labels)
        if len(clouds) != len(labels):
            raise ValueError(f"{len(clouds)} clouds but {len(labels)} labels")
        descs = self._describe_all(clouds, progress)
        return self.fit_descriptors([d.descriptors for d in descs], labels)

    def _per_view_cap(self, n_views: int) -> int | None:
        """Descriptors kept per training view (None: all) from the two limits."""
        caps = []
        if self.max_descriptors_per_view:
            caps.append(int(self.max_descriptors_per_view))
        if self.max_descriptors:
            caps.append(max(1, -(-int(self.max_descriptors) // max(1, n_views))))
        return min(caps) if caps else None

    def fit_descriptors(self, per_view: list[np.ndarray], labels):
        """Train from precomputed descriptors: one (n_i, D) array per view (a feature store)."""
        from .learn import DBNClassifier

        labels = np.asarray(labels)
        rng = np.random.default_rng(self.random_state)
        rows, ys = [], []
        unknown = 0
        cap = self._per_view_cap(sum(1 for d in per_view if len(d)))
        for d, label in zip(per_view, labels, strict=True):
            if len(d) == 0:
                unknown += 1
                continue
            if cap and len(d) > cap:
                d = d[np.sort(rng.choice(len(d), cap, replace=False))]
            rows.append(np.asarray(d, dtype=np.float32))
            ys.append(np.repeat(label, len(d)))
        if not rows:
            raise ValueError("no training view has a descriptor (too few points or no keypoints)")
        X, y = np.concatenate(rows), np.concatenate(ys)
        clf = self.classifier if self.classifier is not None else DBNClassifier.paper(verbose=0,
                                                                                    random_state=self.random_state)
        from sklearn.base import clone

        self.classifier_ = clone(clf).fit(X, y)
        self.classes_ = self.classifier_.classes_
        self.descriptor_prior_ = np.array([np.mean(y == c) for c in self.classes_])
        self.n_unknown_fit_ = unknown
        self.n_descriptors_fit_ = len(X)
        return self

    # --------------------------------------------------------------- inference
    def proba_from_descriptors(self, per_view: list[np.ndarray]) -> np.ndarray:
        """(n_views, n_classes) posteriors from each view's descriptors; NaN rows for empty views."""
        out = np.full((len(per_view), len(self.classes_)), np.nan)
        nonempty = [i for i, d in enumerate(per_view) if len(d)]
        if not nonempty:
            return out
        X = np.concatenate([np.asarray(per_view[i], np.float32) for i in nonempty])
        proba = np.asarray(self.classifier_.predict_proba(X), dtype=np.float64)
        bounds = np.cumsum([0] + [len(per_view[i]) for i in nonempty])
        prior = getattr(self, "descriptor_prior_", None)
        log_prior = 0.0 if prior is None else np.log(np.clip(prior, 1e-12, 1.0))
        for k, i in enumerate(nonempty):
            p = proba[bounds[k]:bounds[k + 1]]
            if self.aggregate == "vote":
                out[i] = np.bincount(p.argmax(1), minlength=p.shape[1]) / len(p)
            else:  # mean log-probability (a product of experts) over the descriptor prior, renormalised
                logp = np.log(np.clip(p, 1e-12, 1.0)).mean(axis=0) - log_prior
                logp -= logp.max()
                out[i] = np.exp(logp) / np.exp(logp).sum()
        return out

    def labels_from_proba(self, proba: np.ndarray) -> np.ndarray:
        unknown = np.isnan(proba).any(axis=1)
        labels = np.empty(len(proba), dtype=object)
        labels[~unknown] = self.classes_[np.nanargmax(proba[~unknown], axis=1)] if (~unknown).any() else []
        labels[unknown] = UNKNOWN
        if not unknown.any():
            return labels.astype(self.classes_.dtype)
        return labels

    def predict_proba(self, clouds) -> np.ndarray:
        """(n_clouds, n_classes) posteriors; a NaN row for a view that cannot be classified."""
        return self.proba_from_descriptors([d.descriptors for d in self._describe_all(clouds)])

    def predict(self, clouds) -> np.ndarray:
        """The class of each cloud, or ``"unknown"`` for a view that cannot be classified."""
        return self.labels_from_proba(self.predict_proba(clouds))

    def score(self, clouds, labels) -> float:
        """Accuracy; an ``"unknown"`` answer counts as wrong."""
        return float(np.mean(self.predict(clouds) == np.asarray(labels)))

    # ------------------------------------------------------------- save / load
    def save(self, folder) -> None:
        """``folder/recognizer.json`` (configuration, classes) and ``folder/classifier.safetensors``."""
        from .learn import DBNClassifier

        if not isinstance(self.classifier_, DBNClassifier):
            raise ValueError("only a Recognizer whose classifier is a DBNClassifier can be saved "
                             "(other estimators would need pickle, which dbn3d never loads)")
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.classifier_.save(folder / "classifier.safetensors")
        params = {k: v for k, v in self.get_params(deep=False).items() if k != "classifier"}
        config = {"format": "dbn3d-recognizer", "version": PIPELINE_VERSION, "params": params,
                  "n_unknown_fit": int(self.n_unknown_fit_), "n_descriptors_fit": int(self.n_descriptors_fit_),
                  "descriptor_prior": [float(x) for x in self.descriptor_prior_]}
        atomic_write_text(folder / "recognizer.json", json.dumps(config, indent=1) + "\n")

    @classmethod
    def load(cls, folder) -> Recognizer:
        """Read a Recognizer written by :meth:`save` (no pickle; clear errors for missing parts)."""
        from .learn import DBNClassifier

        folder = Path(folder)
        cfg_path = folder / "recognizer.json"
        if not cfg_path.exists():
            raise PipelineFormatError(f"{folder}: not a dbn3d model folder (recognizer.json is missing)")
        try:
            config = json.loads(cfg_path.read_text())
        except ValueError as exc:
            raise PipelineFormatError(f"{cfg_path}: unreadable ({exc})") from None
        if config.get("format") != "dbn3d-recognizer":
            raise PipelineFormatError(f"{cfg_path}: not a dbn3d recognizer")
        if config.get("version") != PIPELINE_VERSION:
            raise PipelineFormatError(f"{cfg_path}: recognizer version {config.get('version')!r}, this dbn3d reads "
                                      f"{PIPELINE_VERSION}")
        if not (folder / "classifier.safetensors").exists():
            raise PipelineFormatError(f"{folder}: classifier.safetensors is missing")
        model = cls(**config["params"])
        model.classifier_ = DBNClassifier.load(folder / "classifier.safetensors")
        model.classifier = None
        model.classes_ = model.classifier_.classes_
        model.n_unknown_fit_ = config.get("n_unknown_fit", 0)
        model.n_descriptors_fit_ = config.get("n_descriptors_fit", 0)
        prior = config.get("descriptor_prior")
        if prior is not None:
            if len(prior) != len(model.classes_):
                raise PipelineFormatError(f"{cfg_path}: descriptor_prior has {len(prior)} values for "
                                          f"{len(model.classes_)} classes")
            model.descriptor_prior_ = np.asarray(prior, dtype=np.float64)
        return model

