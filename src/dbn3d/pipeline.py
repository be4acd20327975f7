"""The recognition pipeline: a cloud in, a label and a confidence out.

Per cloud: (optional preprocessing) -> normals -> keypoints -> descriptors (NaN rows dropped
and counted) -> the classifier scores every keypoint descriptor -> the view's class from the
keypoints' posteriors. ``aggregate="global"`` instead describes each view by one descriptor at
its centroid, with a radius covering the object (the other reading of the paper's "input layer =
size of the descriptor").

The feature settings and their defaults are :mod:`dbn3d.description`'s; the rule of every setting
:mod:`dbn3d.settings`'; how two experts are fused and their weight chosen :mod:`dbn3d.fusion`'s.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from ._validation import check_training_classes, warn_single_view_classes
from .cloud import PointCloud
from .description import (
    DEFAULT_NORMAL_RADIUS,
    DEFAULT_SIFT,
    DEFAULT_SUPPORT_RADIUS,
    Description,
    FeatureParams,
    describe,
)
from .errors import PipelineFormatError
from .fusion import CASCADE_CONFIDENCE, UNKNOWN_QUANTILE, fuse_log_posteriors, select_on_held_out
from .openset import UNKNOWN, class_ranges, decide, rejection_threshold, silhouettes
from .settings import (
    DEFAULT_CLASSIFIER_GRID,
    DEFAULT_GLOBAL_SMOOTHING,
    DEFAULT_PROBA_FLOOR,
    FUSIONS,
    PARAM_RULES,
    default_classifier,
    default_global_classifier,
)

# describe, Description, FeatureParams and the feature defaults are dbn3d.description's, the fusion rule
# dbn3d.fusion's, UNKNOWN dbn3d.openset's, the settings' defaults and rules dbn3d.settings', named here too
__all__ = ["Recognizer", "Description", "describe", "FeatureParams", "fuse_log_posteriors", "UNKNOWN", "UNKNOWN_QUANTILE",
           "DEFAULT_SIFT", "DEFAULT_SUPPORT_RADIUS", "PipelineFormatError"]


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
        Any scikit-learn classifier with ``predict_proba``; default ``DBNClassifier.regularized()``.
    aggregate : {"mean_log_proba", "vote", "global"}, default="mean_log_proba"
        How a view's keypoints decide its class. ``"mean_log_proba"``: the naive-Bayes product
        of the keypoints' posteriors with the training prior of *descriptors* divided out,
        ``log p(c | view) = mean_i log max(p(c | x_i), proba_floor) - log prior(c)`` (up to a
        constant): without the correction, classes whose views give many keypoints (a textured
        food bag) win the views that give few. ``"vote"``: the majority of the keypoints' classes.
        ``"global"``: one descriptor per view (see :func:`describe`).
    voxel_leaf : float, optional
        Voxel-grid leaf (metres) applied to every cloud first (its old name, ``preprocess``, in
        a saved model or a store still loads).
    max_descriptors_per_view : int, optional
        Training uses at most this many (random, seeded) descriptors of each view.
    max_descriptors : int, optional
        A budget for the whole training set: at most ``ceil(max_descriptors / n_views)``
        descriptors of each training view (and at most ``max_descriptors_per_view``). A fixed
        budget keeps the training cost, and the training-set size, the same across protocols
        whose training views number 120 or 720.
    fusion : {"local", "global", "fused"}, default="fused"
        What decides a view: its keypoints' descriptors (``"local"``, the paper's pipeline), one
        whole-view descriptor through a view-level classifier (``"global"``), or both, as a
        weighted product of the two experts' posteriors (``"fused"``):
        ``log p(c | view) = w log p_local(c | view) + (1 - w) log p_global(c | view)``.
    global_descriptor : str, default="colour-shape"
        The whole-view descriptor (:data:`dbn3d.features.GLOBAL_DESCRIPTORS`) of ``"global"``
        and ``"fused"``.
    local_part : str, "auto" or None, default="auto"
        Which columns of a keypoint descriptor that begins with another (CSHOT: ``"shot"``, its
        352 shape values) the local classifier reads: None, the whole descriptor; ``"shot"``,
        the shape part alone; ``"auto"``: chosen with ``fusion_weight`` and ``global_part`` on
        the validation split (one more validation fit of the classifier). Colour tells the views
        of a known object apart, and misleads on an object never seen (docs/accuracy.md).
    global_part : str, "auto" or None, default="auto"
        Which columns of a descriptor made of parts (``colour-shape``: ``"colour"`` and
        ``"shape"``) the view-level classifier reads: None, the whole descriptor; a part's name,
        that part alone; ``"auto"``: the whole or one part, chosen with ``fusion_weight`` on
        the same validation split (the held-out instance of a category task tells whether colour
        carries over to new objects; on generated categories it does not, docs/accuracy.md).
        A descriptor without parts is always used whole.
    global_classifier : estimator, optional
        The view-level classifier; default a standardised multinomial logistic regression.
    fusion_weight : float in [0, 1] or "auto", default="auto"
        ``w`` above. ``"auto"``: chosen on a validation split of the *training* views (one
        whole group of each class held out, by the ``groups`` given to :meth:`fit`: a video
        for instance tasks, an instance for category tasks), among 0, 0.1, ..., 1: the smallest
        within one standard error of the best validation accuracy (the one-standard-error rule);
        then both experts are trained again on all training views.
    classifier_grid : dict of lists, "auto" or None, default=None
        Settings of the classifier to choose from (as scikit-learn's ``param_grid``), on the
        same validation split as ``fusion_weight`` and jointly with it; the chosen one is then
        trained on all training views. ``"auto"``: for the default classifier, its input
        dropout, 0 or 0.2 (:data:`dbn3d.settings.DEFAULT_CLASSIFIER_GRID`; docs/accuracy.md, "Real apples", measures
        it). Not the default: it trains the validation fits twice.
    unknown_threshold : float in [0, 1), "auto" or None, default=None
        Open set: :meth:`predict` answers ``"unknown"`` for a view whose highest posterior is
        below it (a view of none of the training classes). None: every classifiable view gets a
        class (the protocols' closed set). ``"auto"``: chosen on the validation split of the
        training views (as ``fusion_weight``) so that a fraction :data:`dbn3d.fusion.UNKNOWN_QUANTILE` (5 %)
        of the held-out views of known classes would be rejected. Wherever a threshold applies, a
        view whose silhouette is smaller than every training view of its class is ``"unknown"``
        too (:mod:`dbn3d.openset`, the one rule).
    calibration : None or "temperature", default=None
        ``"temperature"``: the posteriors are temperature-scaled (their log divided by T, then
        renormalised; Guo et al., ICML 2017), T fitted by likelihood on the validation split of
        the training views (as ``fusion_weight``), before the open-set threshold is chosen on
        them. The argmax of every view stays; the printed confidence moves towards the
        accuracy. None: no scaling (T = 1).
    proba_floor : float in (0, 1), default=1e-12
        ``mean_log_proba`` floors each keypoint's posterior here before the logarithm. The
        default only keeps the logarithm finite: the plain product, in which one keypoint that
        gives a class (almost) no probability vetoes it (the product rule's weakness to near-zero
        estimates; Kittler, Hatef, Duin and Matas, "On combining classifiers", TPAMI 1998). A
        higher floor (1e-4) helps ``fusion="local"`` and shifts what the fused default's weight
        means (docs/accuracy.md, "One keypoint's veto").
    global_smoothing : float in [0, 1), default=0.1
        A fused model multiplies the keypoints' posterior with the whole view's mixed with the
        uniform one, ``(1 - s) p_global + s / K``: a whole view that is confidently wrong (the
        colour of an object never seen, under another light) gives no class less than s / K and
        cannot veto the keypoints' answer alone -- the product rule's weakness again (Kittler et
        al. 1998), here for the expert whose 22-172 numbers a view a logistic regression fits
        most sharply. It applies to the fusion and to the choice of its weight; 0 is the plain
        product (models saved before the setting). docs/accuracy.md, "A whole view's veto".
    cascade : float in [0, 1] or None, default=0.95
        :func:`dbn3d.recognize_scene` (``dbn3d scene``) answers an object of a fused model by its whole
        view alone when that view's posterior reaches it (0: every object, None: none; ``cascade_proba``).
    random_state : int, optional

    Attributes
    ----------
    classes_ : ndarray
    classifier_ : the fitted classifier
    n_unknown_fit_ : int
        Training views without any descriptor (left out of training, counted here).
    descriptor_prior_ : ndarray of shape (n_classes,)
        Fraction of the training descriptors of each class (divided out by ``mean_log_proba``).
    global_classifier_ : the fitted view-level classifier (``"global"`` and ``"fused"``)
    local_part_ : str or None
        The part of the keypoint descriptor the local classifier reads (None: all of it).
    global_part_ : str or None
        The part of the whole-view descriptor it reads (None: all of it).
    fusion_weight_ : float
        The local expert's weight used (1 for ``"local"``, 0 for ``"global"``).
    classifier_params_ : dict
        The settings chosen from ``classifier_grid`` (empty when there was no choice).
    selection_ : dict
        When a choice was made: the validation views, the chosen settings and weight, and the
        validation accuracy of every candidate.
    unknown_threshold_ : float or None
        The rejection threshold in use (``unknown_threshold``, or the one chosen for ``"auto"``).
    calibrated_threshold_ : float or None
        The threshold ``"auto"`` chooses, computed whenever a validation split was made (also when
        it is not applied); ``dbn3d predict --min-confidence auto`` applies it.
    temperature_ : float
        The temperature applied to the posteriors (1.0 unless ``calibration="temperature"``).
    aspect_range_, aspect_margin_ : ndarray of shape (n_classes, 2) or None, float or None
        The lowest and highest ratio of the two largest extents of each class's training views, and
        the margin the open set's proportions test allows (:func:`dbn3d.openset.decide`).
    smallest_view_, size_margin_ : ndarray of shape (n_classes, 2) or None, float or None
        The open set's size test (:mod:`dbn3d.openset`): each class's smallest training view (the
        two largest extents of its whole view, metres) and the factor a view may fall short of it.

    Notes
    -----
    A view with fewer than 30 points or without a valid descriptor cannot be classified:
    :meth:`predict` answers ``"unknown"`` (:data:`UNKNOWN`) for it and :meth:`predict_proba`
    gives a row of NaN.
    """

    def __init__(self, *, keypoints="sift", descriptor="cshot", support_radius=DEFAULT_SUPPORT_RADIUS,
                 normal_radius=DEFAULT_NORMAL_RADIUS, keypoint_params=None, classifier=None, aggregate="mean_log_proba", voxel_leaf=None,
                 max_descriptors_per_view=None, max_descriptors=None, fusion="fused", global_descriptor="colour-shape",
                 local_part="auto", global_part="auto", global_classifier=None, fusion_weight="auto", classifier_grid=None, unknown_threshold=None,
                 calibration=None, proba_floor=DEFAULT_PROBA_FLOOR, global_smoothing=DEFAULT_GLOBAL_SMOOTHING, cascade=CASCADE_CONFIDENCE, random_state=None):
        self.keypoints = keypoints
        self.descriptor = descriptor
        self.support_radius = support_radius
        self.normal_radius = normal_radius
        self.keypoint_params = keypoint_params
        self.classifier = classifier
        self.aggregate = aggregate
        self.voxel_leaf = voxel_leaf
        self.max_descriptors_per_view = max_descriptors_per_view
        self.max_descriptors = max_descriptors
        self.fusion = fusion
        self.global_descriptor = global_descriptor
        self.local_part = local_part
        self.global_part = global_part
        self.global_classifier = global_classifier
        self.fusion_weight = fusion_weight
        self.classifier_grid = classifier_grid
        self.proba_floor = proba_floor
        self.global_smoothing = global_smoothing
        self.unknown_threshold = unknown_threshold
        self.calibration = calibration
        self.cascade = cascade
        self.random_state = random_state

    # ---------------------------------------------------------------- features
    @classmethod
    def from_store(cls, store, **params) -> Recognizer:
        """An unfitted Recognizer that describes new clouds as ``store`` (a
        :class:`dbn3d.store.FeatureStore`) was extracted: same keypoints, descriptor, radii,
        voxel leaf and whole-view descriptor (its :class:`FeatureParams`). ``params`` set anything
        else (classifier, fusion, ...) or override those."""
        f = FeatureParams.from_dict(store.features)
        base = {"keypoints": f.keypoints, "descriptor": f.descriptor, "support_radius": f.support_radius,
                "normal_radius": f.normal_radius, "keypoint_params": f.keypoint_params,
                "voxel_leaf": f.voxel_leaf, "global_descriptor": f.global_descriptor or "colour-shape"}
        if f.aggregate == "global":
            base["aggregate"] = "global"
        return cls(**{**base, **params})

    def feature_params(self) -> FeatureParams:
        """The settings that decide this recognizer's descriptors (what a feature store records)."""
        return FeatureParams(descriptor=self.descriptor, keypoints=self.keypoints,
                             support_radius=self.support_radius, normal_radius=self.normal_radius,
                             keypoint_params=self.keypoint_params, aggregate=self.aggregate,
                             voxel_leaf=self.voxel_leaf,
                             global_descriptor=self.global_descriptor if self.fusion != "local" else None)

    def _check_fusion(self):
        if self.fusion not in FUSIONS:
            raise ValueError(f"fusion must be one of {', '.join(FUSIONS)}, got {self.fusion!r}")
        for kind, name in (("local", self.descriptor), ("global", self.global_descriptor)):
            part, cols = getattr(self, f"{kind}_part", None), self._part_columns(kind)
            if not (part is None or part == "auto" or (isinstance(part, str) and part in cols)):
                raise ValueError(f"{kind}_part must be None, 'auto' or a part of {name!r} "
                                 f"({', '.join(cols) or 'it has none'}), got {part!r}")
        said = {"unknown_threshold": "None, 'auto' or a number in [0, 1)", "calibration": "None or 'temperature'",
                "cascade": "None or a number in [0, 1]", "fusion_weight": "'auto' or a number in [0, 1]"}
        for name in ("fusion_weight", "unknown_threshold", "calibration", "cascade", "proba_floor", "global_smoothing"):
            ok, what = PARAM_RULES[name]  # the rule a saved file's value is checked by, in Python's words
            if not ok(getattr(self, name)):
                raise ValueError(f"{name} must be {said.get(name, what)}, got {getattr(self, name)!r}")

    def describe(self, cloud: PointCloud, *, local: bool | None = None) -> Description:
        """The descriptors of one cloud with this recognizer's parameters; ``local=False``: its
        whole-view descriptor alone (default: the keypoints too, unless ``fusion="global"``)."""
        if self.aggregate not in ("mean_log_proba", "vote", "global"):
            raise ValueError(f"aggregate must be 'mean_log_proba', 'vote' or 'global', got {self.aggregate!r}")
        self._check_fusion()
        d = self.feature_params().describe(cloud, local=self.fusion != "global" if local is None else local)
        if getattr(self, "aspect_range_", None) is not None and getattr(self, "aspect_margin_", None):
            from .features.whole import veil_free_silhouette

            d.silhouette = veil_free_silhouette(cloud)  # what the open set's proportions test reads
        return d

    def _descriptor_entry(self, kind: str):
        """The registered keypoint (``kind="local"``) or whole-view descriptor, or None."""
        from .features import GLOBAL_DESCRIPTORS, LOCAL_DESCRIPTORS

        table, name = (LOCAL_DESCRIPTORS, self.descriptor) if kind == "local" else \
            (GLOBAL_DESCRIPTORS, self.global_descriptor)
        return table.get(name) if isinstance(name, str) else None

    def _part_columns(self, kind: str = "global") -> dict[str, slice]:
        entry = self._descriptor_entry(kind)
        return entry.part_columns() if entry is not None else {}

    def _parts(self, kind: str, width: int | None) -> list[str | None]:
        """The parts ``local_part`` / ``global_part`` lets the validation split choose from (None:
        the whole) for descriptors ``width`` numbers long: ``"auto"`` has parts to offer only when
        that is the registered descriptor's length (not for descriptors of a caller's own making)."""
        part = getattr(self, f"{kind}_part", None)
        expert_unused = self.fusion == ("global" if kind == "local" else "local")
        if part is None or expert_unused:
            return [None]
        entry = self._descriptor_entry(kind)
        fits = entry is not None and width == entry.length
        if part == "auto":
            return [None, *self._part_columns(kind)] if fits else [None]
        if not fits:
            name = self.descriptor if kind == "local" else self.global_descriptor
            raise ValueError(f"{kind}_part={part!r} needs {name!r} descriptors of "
                             f"{entry.length if entry else '?'} numbers, got {width}")
        return [part]

    def _part(self, X, part, kind: str = "global"):
        """The columns of descriptors ``X`` (n, length) that ``part`` names (all for None)."""
        return X if part is None else X[:, self._part_columns(kind)[part]]

    @staticmethod
    def _globals(descs):
        none = not descs or any(d.global_descriptor is None for d in descs)
        return None if none else np.stack([d.global_descriptor for d in descs])

    def _describe_all(self, clouds, progress=False):
        from tqdm.auto import tqdm
        return [self.describe(c) for c in tqdm(clouds, desc="describing", unit="view", disable=not progress)]

    # ---------------------------------------------------------------- training
    def fit(self, clouds, labels, *, groups=None, progress=False):
        """Describe every cloud and train the classifier on all their descriptors.

        ``groups`` (one per cloud, optional): the video or instance of each view, from which a
        classifier with early stopping holds out one whole group per class for validation
        (:func:`dbn3d.protocols.validation_groups` gives the protocols' rule).
        """
        labels = np.asarray(labels)
        if len(clouds) != len(labels):
            raise ValueError(f"{len(clouds)} clouds but {len(labels)} labels")
        if not len(labels):
            raise ValueError("no training views: fit needs views of at least two classes")
        descs = self._describe_all(clouds, progress)
        return self.fit_descriptors([d.descriptors for d in descs], labels, groups=groups, progress=progress,
                                    global_descriptors=self._globals(descs))

    def _per_view_cap(self, n_views: int) -> int | None:
        """Descriptors kept per training view (None: all) from the two limits."""
        caps = [int(self.max_descriptors_per_view)] if self.max_descriptors_per_view else []
        if self.max_descriptors:
            caps.append(max(1, -(-int(self.max_descriptors) // max(1, n_views))))
        return min(caps) if caps else None

    def fit_descriptors(self, per_view: list[np.ndarray], labels, *, groups=None, progress=False,
                        global_descriptors=None):
        """Train from precomputed descriptors: one (n_i, D) array per view (a feature store).

        ``groups``: one per view, as in :meth:`fit`; ``progress``: the classifier reports its
        epochs with a bar (rate and ETA) when it can; ``global_descriptors`` (n_views, G): the
        views' whole-view descriptors, needed by ``fusion="global"`` and ``"fused"``.
        """
        self._check_fusion()
        labels = np.asarray(labels)
        if len(per_view) != len(labels):
            raise ValueError(f"{len(per_view)} views but {len(labels)} labels")
        if not len(labels):
            raise ValueError("no training views: fit needs views of at least two classes")
        if groups is not None and len(groups) != len(labels):
            raise ValueError(f"{len(groups)} groups for {len(labels)} views")
        if self.fusion != "local":
            if global_descriptors is None:
                raise ValueError(f"fusion={self.fusion!r} needs the views' global descriptors "
                                 f"({self.global_descriptor}); a feature store extracted before dbn3d 0.2 has none")
            global_descriptors = np.asarray(global_descriptors, dtype=np.float32)
            if len(global_descriptors) != len(labels):
                raise ValueError(f"{len(global_descriptors)} global descriptors for {len(labels)} views")
        self.classes_ = np.unique(labels)
        check_training_classes(labels, model="a recognizer")
        warn_single_view_classes(labels)
        weight = {"local": 1.0, "global": 0.0}.get(self.fusion, self.fusion_weight)
        grid = self._grid() if self.fusion != "global" else [{}]
        params = grid[0]
        self.unknown_threshold_ = None if self.unknown_threshold == "auto" else self.unknown_threshold
        self.calibrated_threshold_ = None
        self.temperature_ = 1.0
        self.smallest_view_, self.size_margin_ = None, None
        self.aspect_range_, self.aspect_margin_ = None, None
        widths = {np.shape(d)[1] for d in per_view if len(d) and np.ndim(d) == 2}
        lparts = self._parts("local", widths.pop() if len(widths) == 1 else None)
        gparts = self._parts("global", None if global_descriptors is None else global_descriptors.shape[1])
        lpart, gpart = lparts[0], gparts[0]
        if weight == "auto" or len(grid) > 1 or len(lparts) > 1 or len(gparts) > 1 or self.unknown_threshold == "auto" \
                or getattr(self, "calibration", None) == "temperature":
            params, weight, lpart, gpart = self._select(per_view, labels, groups, global_descriptors, grid, weight,
                                                        lparts, gparts, progress)
        self.fusion_weight_ = float(weight)
        self.local_part_, self.global_part_ = lpart, gpart
        self.classifier_params_ = params
        if self.fusion != "global":
            self._fit_local(per_view, labels, groups, progress, params, lpart)
        else:
            self.descriptor_prior_ = np.full(len(self.classes_), 1.0 / len(self.classes_))
            self.n_unknown_fit_ = 0
            self.n_descriptors_fit_ = 0
        if self.fusion != "local":
            self.global_classifier_ = self._fit_global(global_descriptors, labels, gpart)
            self.smallest_view_, self.aspect_range_ = class_ranges(silhouettes(self, global_descriptors), labels,
                                                                   self.classes_)
        return self

    def calibrate_descriptors(self, per_view: list[np.ndarray], labels, global_descriptors=None) -> dict:
        """Refit the temperature and open-set threshold (:func:`dbn3d.fusion.calibrate`: what it set) on
        views the fitted model was not trained on, given as :meth:`fit_descriptors` takes them."""
        from .fusion import calibrate

        labels = np.asarray(labels)
        if not np.isin(labels, self.classes_).all():
            raise ValueError(f"calibration labels the model does not know: {sorted(set(labels) - set(self.classes_))}")
        kept, self.temperature_ = self.temperature_, 1.0
        try:  # the posteriors before any temperature
            proba = self.proba_from_descriptors(per_view, global_descriptors)
        finally:
            self.temperature_ = kept
        ok = np.isfinite(proba).all(axis=1)
        sizes = silhouettes(self, global_descriptors)
        return calibrate(self, proba[ok], np.searchsorted(self.classes_, labels[ok]),
                         sizes=None if sizes is None else sizes[ok], smallest=getattr(self, "smallest_view_", None),
                         aspects=getattr(self, "aspect_range_", None))

    def _fit_global(self, G, labels, part=None):
        from sklearn.base import clone

        G = self._part(G, part)
        ok = np.isfinite(G).all(axis=1)
        if len(np.unique(labels[ok])) < 2:
            raise ValueError("fewer than two classes have views with a global descriptor")
        clf = clone(self.global_classifier) if self.global_classifier is not None else default_global_classifier()
        return clf.fit(G[ok], labels[ok])

    def _grid(self) -> list[dict]:
        """The classifier settings to choose from (one empty dict: nothing to choose)."""
        grid = self.classifier_grid
        if grid == "auto":
            grid = DEFAULT_CLASSIFIER_GRID if self.classifier is None else None
        if not grid:
            return [{}]
        from sklearn.model_selection import ParameterGrid

        return list(ParameterGrid(grid))

    def _select(self, per_view, labels, groups, G, grid, weight, lparts=(None,), gparts=(None,), progress=False):
        """:func:`dbn3d.fusion.select_on_held_out` for this Recognizer."""
        base = self.classifier if self.classifier is not None else default_classifier(self.random_state)
        return select_on_held_out(self, per_view, labels, groups, G, grid, weight, lparts, gparts, progress, base=base)

    def _fit_local(self, per_view, labels, groups, progress, params=None, part=None):
        import inspect

        from sklearn.base import clone

        rng = np.random.default_rng(self.random_state)
        rows, ys, gs = [], [], []
        unknown = 0
        cap = self._per_view_cap(sum(1 for d in per_view if len(d)))
        for i, (d, label) in enumerate(zip(per_view, labels, strict=True)):
            if len(d) == 0:
                unknown += 1
                continue
            if cap and len(d) > cap:
                d = d[np.sort(rng.choice(len(d), cap, replace=False))]
            rows.append(np.asarray(self._part(np.asarray(d), part, "local"), dtype=np.float32))
            ys.append(np.repeat(label, len(d)))
            if groups is not None:
                gs.append(np.repeat(np.asarray(groups, dtype=object)[i:i + 1].astype(str), len(d)))
        if not rows:
            raise ValueError("no training view has a descriptor (too few points or no keypoints)")
        X, y = np.concatenate(rows), np.concatenate(ys)
        clf = clone(self.classifier if self.classifier is not None else default_classifier(self.random_state))
        if params:
            clf.set_params(**params)
        if progress and "verbose" in clf.get_params():
            clf.set_params(verbose=max(1, int(clf.get_params()["verbose"] or 0)))
        fit_params = {}
        if groups is not None and "groups" in inspect.signature(clf.fit).parameters:
            fit_params["groups"] = np.concatenate(gs)
        self.classifier_ = clf.fit(X, y, **fit_params)
        if self.fusion == "local":  # classes without any descriptor are not learnt
            self.classes_ = self.classifier_.classes_
        elif not np.array_equal(self.classifier_.classes_, self.classes_):
            missing = sorted(set(self.classes_.tolist()) - set(self.classifier_.classes_.tolist()))
            raise ValueError(f"no training view of {missing} has a descriptor")
        self.descriptor_prior_ = np.array([np.mean(y == c) for c in self.classes_])
        self.n_unknown_fit_ = unknown
        self.n_descriptors_fit_ = len(X)

    # --------------------------------------------------------------- inference
    def proba_from_descriptors(self, per_view: list[np.ndarray], global_descriptors=None, *,
                               expert: str | None = None) -> np.ndarray:
        """(n_views, n_classes) posteriors from each view's descriptors (and whole-view
        descriptors, (n_views, G), for ``"global"`` / ``"fused"``); NaN rows for views that
        cannot be classified. A fused view with only one expert's evidence gets that expert's.
        ``expert="local"`` or ``"global"`` gives one expert's posteriors of a fused model."""
        from sklearn.utils.validation import check_is_fitted

        from .learn.proba import apply_temperature

        check_is_fitted(self, "classes_")  # scikit-learn's NotFittedError before fit or load
        fusion = getattr(self, "fusion", "local")
        if expert is not None:
            if expert not in FUSIONS or (fusion != "fused" and expert != fusion):
                raise ValueError(f"expert must be one of the model's experts ({fusion!r} model), got {expert!r}")
            fusion = expert
        T = getattr(self, "temperature_", 1.0) if expert is None else 1.0  # the model's own output is calibrated
        if fusion == "local":
            return apply_temperature(self._local_proba(per_view), T)
        if global_descriptors is None:
            raise ValueError(f"fusion={fusion!r} needs the views' global descriptors")
        G = np.asarray(global_descriptors, dtype=np.float32).reshape(len(per_view), -1)
        log_g = np.log(np.clip(self._global_proba(G), 1e-12, 1.0))
        if fusion == "global":
            return apply_temperature(np.exp(log_g), T)
        log_l = np.log(np.clip(self._local_proba(per_view), 1e-12, 1.0))
        return apply_temperature(fuse_log_posteriors(log_l, log_g, self.fusion_weight_, self.global_smoothing), T)

    def _global_proba(self, G) -> np.ndarray:
        out = np.full((len(G), len(self.classes_)), np.nan)
        ok = np.isfinite(G).all(axis=1)
        if ok.any():
            part = self._part(G[ok], getattr(self, "global_part_", None))
            proba = np.asarray(self.global_classifier_.predict_proba(part), dtype=np.float64)
            cols = np.searchsorted(self.classes_, self.global_classifier_.classes_)
            out[ok] = 1e-12
            out[np.ix_(np.flatnonzero(ok), cols)] = proba
        return out

    def _local_proba(self, per_view: list[np.ndarray]) -> np.ndarray:
        out = np.full((len(per_view), len(self.classes_)), np.nan)
        nonempty = [i for i, d in enumerate(per_view) if len(d)]
        if not nonempty:
            return out
        X = np.concatenate([np.asarray(per_view[i], np.float32) for i in nonempty])
        X = self._part(X, getattr(self, "local_part_", None), "local")
        proba = np.asarray(self.classifier_.predict_proba(X), dtype=np.float64)
        bounds = np.cumsum([0] + [len(per_view[i]) for i in nonempty])
        prior = getattr(self, "descriptor_prior_", None)
        log_prior = 0.0 if prior is None else np.log(np.clip(prior, 1e-12, 1.0))
        for k, i in enumerate(nonempty):
            p = proba[bounds[k]:bounds[k + 1]]
            if self.aggregate == "vote":
                out[i] = np.bincount(p.argmax(1), minlength=p.shape[1]) / len(p)
            else:  # mean log-probability (a product of experts) over the descriptor prior, renormalised
                logp = np.log(np.clip(p, self.proba_floor, 1.0)).mean(axis=0) - log_prior
                logp -= logp.max()
                out[i] = np.exp(logp) / np.exp(logp).sum()
        return out

    def rejection_threshold(self, min_confidence=None) -> float | None:
        """The open-set threshold a prediction applies (:func:`dbn3d.openset.rejection_threshold`):
        None, the model's own; ``"auto"``, the calibrated one; a number in [0, 1), that one."""
        return rejection_threshold(self, min_confidence)

    def labels_from_proba(self, proba: np.ndarray, min_confidence=None, global_descriptors=None,
                          view_silhouettes=None) -> np.ndarray:
        """The class of each posterior row, or :data:`UNKNOWN` by the one open-set rule,
        :func:`dbn3d.openset.decide` (the size test needs the views' ``global_descriptors``, (n, G);
        the proportions test their ``view_silhouettes``, (n, 2), :attr:`Description.silhouette`)."""
        return decide(self, proba, min_confidence, global_descriptors, view_silhouettes)[0]

    def top_classes(self, proba: np.ndarray, k: int = 3) -> list[tuple[str, float]]:
        """The ``k`` most probable classes of one posterior row (n_classes,), as (class, posterior)
        pairs, most probable first; [] for a NaN row (a view that cannot be classified). What
        ``dbn3d predict`` and ``dbn3d scene`` print beside the label of :meth:`labels_from_proba`."""
        proba = np.asarray(proba)
        if np.isnan(proba).any():
            return []
        order = np.argsort(-proba, kind="stable")[:k]
        return [(str(self.classes_[i]), float(proba[i])) for i in order]

    def predict_proba(self, clouds) -> np.ndarray:
        """(n_clouds, n_classes) posteriors; a NaN row for a view that cannot be classified."""
        return self._proba_and_globals(clouds)[0]

    def predict(self, clouds, min_confidence=None) -> np.ndarray:
        """The class of each cloud, or ``"unknown"`` for a view that cannot be classified or that
        the open set rejects (:meth:`labels_from_proba`)."""
        proba, G, S = self._proba_and_globals(clouds)
        return self.labels_from_proba(proba, min_confidence, G, S)

    def _proba_and_globals(self, clouds):
        """Posteriors, whole-view descriptors and silhouettes (:func:`view_silhouettes`) of ``clouds``."""
        from sklearn.utils.validation import check_is_fitted

        from .description import view_silhouettes

        check_is_fitted(self, "classes_")  # before describing every cloud
        descs = self._describe_all(clouds)
        G = self._globals(descs)
        return self.proba_from_descriptors([d.descriptors for d in descs], G), G, view_silhouettes(descs)

    def score(self, clouds, labels) -> float:
        """Accuracy; an ``"unknown"`` answer counts as wrong."""
        return float(np.mean(self.predict(clouds) == np.asarray(labels)))

    # ------------------------------------------------------------- save / load
    def save(self, folder) -> None:
        """``folder/recognizer.json`` (configuration, classes, checksums) and the keypoint classifier's
        file it names; atomic as a whole (:func:`dbn3d.model_file.save_recognizer`)."""
        from .model_file import save_recognizer

        save_recognizer(self, folder)

    @classmethod
    def load(cls, folder, *, trust_unverified: bool = False) -> Recognizer:
        """Read a Recognizer written by :meth:`save` (no pickle; every field validated; the
        checksums required unless ``trust_unverified``: :func:`dbn3d.model_file.load_recognizer`)."""
        from .model_file import load_recognizer

        return load_recognizer(cls, folder, trust_unverified=trust_unverified)
