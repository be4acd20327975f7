"""Evaluation protocols: functions from a dataset's views to train / test view indices.

Each takes the view records (anything with ``category``, ``instance``, ``video``, ``frame``) and
returns a list of :class:`Split` (one for single-split protocols, one per trial otherwise), so
every protocol is testable without training.

* ``paper-instance``: one instance per category (10 classes), its views split at random
  (the paper's instance recognition, its classes of about 200 test views each);
* ``paper-category``: three instances per category, views split at random, label = category;
* ``lai-instance``: every instance, leave-sequence-out: train videos 1 and 4, test video 2
  (Lai et al. 2011);
* ``lai-acf``: alternating contiguous frames: each video cut into 3 chunks of frames, 2 of an
  object's 9 chunks held out, repeated over ``n_trials`` seeded draws;
* ``lai-category``: leave-one-instance-out: in each trial one instance per category is held
  out (the official trials where given, seeded random ones otherwise), label = category.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from ._validation import class_noun, shown_names

__all__ = ["Split", "PROTOCOLS", "make_splits", "check_split", "task_of", "validation_groups", "task_groups",
           "ProtocolSplit", "LeaveSequenceOut", "LeaveInstanceOut"]


@dataclass
class Split:
    train: np.ndarray
    test: np.ndarray
    task: str  # "instance" or "category"
    name: str = ""

    def __post_init__(self):  # integer indices, also when a part is empty (np.array([]) is float)
        self.train = np.asarray(self.train, dtype=np.intp)
        self.test = np.asarray(self.test, dtype=np.intp)


def _by(views, key):
    groups = defaultdict(list)
    for i, v in enumerate(views):
        groups[key(v)].append(i)
    return groups


def _instance_number(instance: str) -> int:
    return int(instance.rsplit("_", 1)[1])


def _random_split(indices, test_fraction, rng):
    idx = np.array(sorted(indices))
    perm = rng.permutation(len(idx))
    n_test = int(round(len(idx) * test_fraction))
    return idx[perm[n_test:]], idx[perm[:n_test]]


def paper_instance(views, *, seed=0, test_fraction=0.5, **_):
    rng = np.random.default_rng(seed)
    by_cat = _by(views, lambda v: v.category)
    chosen = {cat: min({views[i].instance for i in idx}, key=_instance_number) for cat, idx in by_cat.items()}
    train, test = [], []
    for cat, instance in sorted(chosen.items()):
        tr, te = _random_split([i for i in by_cat[cat] if views[i].instance == instance], test_fraction, rng)
        train.append(tr)
        test.append(te)
    return [Split(np.sort(np.concatenate(train)), np.sort(np.concatenate(test)), "instance", "paper-instance")]


def paper_category(views, *, seed=0, test_fraction=0.5, instances_per_category=3, **_):
    rng = np.random.default_rng(seed)
    by_cat = _by(views, lambda v: v.category)
    train, test = [], []
    for cat in sorted(by_cat):
        names = sorted({views[i].instance for i in by_cat[cat]}, key=_instance_number)[:instances_per_category]
        tr, te = _random_split([i for i in by_cat[cat] if views[i].instance in names], test_fraction, rng)
        train.append(tr)
        test.append(te)
    return [Split(np.sort(np.concatenate(train)), np.sort(np.concatenate(test)), "category", "paper-category")]


def lai_instance(views, **_):
    train = [i for i, v in enumerate(views) if v.video in (1, 4)]
    test = [i for i, v in enumerate(views) if v.video == 2]
    return [Split(np.array(train), np.array(test), "instance", "lai-instance")]


def lai_acf(views, *, seed=0, n_trials=3, **_):
    rng = np.random.default_rng(seed)
    chunk_of = {}
    for (_instance, _video), idx in _by(views, lambda v: (v.instance, v.video)).items():
        frames = sorted(idx, key=lambda i: views[i].frame)
        for k, i in enumerate(frames):
            chunk_of[i] = (views[i].video, min(2, 3 * k // max(len(frames), 1)))
    splits = []
    for t in range(n_trials):
        held = {}
        for instance in sorted({v.instance for v in views}):
            chunks = sorted({chunk_of[i] for i, v in enumerate(views) if v.instance == instance})
            pick = rng.choice(len(chunks), size=min(2, len(chunks)), replace=False)
            held[instance] = {chunks[p] for p in pick}
        test = np.array([i for i, v in enumerate(views) if chunk_of[i] in held[v.instance]])
        train = np.array([i for i, v in enumerate(views) if chunk_of[i] not in held[v.instance]])
        splits.append(Split(train, test, "instance", f"lai-acf trial {t + 1}"))
    return splits


def lai_category(views, *, seed=0, n_trials=10, trials=None, **_):
    """``trials``: list of {category: held-out instance} (read_trials); else seeded random ones."""
    categories = sorted({v.category for v in views})
    instances = {c: sorted({v.instance for v in views if v.category == c}, key=_instance_number) for c in categories}
    if trials is None:
        rng = np.random.default_rng(seed)
        trials = [{c: instances[c][rng.integers(len(instances[c]))] for c in categories} for _ in range(n_trials)]
    splits = []
    for t, trial in enumerate(trials):
        held = {trial[c] for c in categories if c in trial}
        test = np.array([i for i, v in enumerate(views) if v.instance in held])
        train = np.array([i for i, v in enumerate(views) if v.instance not in held and v.category in trial])
        splits.append(Split(train, test, "category", f"lai-category trial {t + 1}"))
    return splits


PROTOCOLS = {"paper-instance": paper_instance, "paper-category": paper_category, "lai-instance": lai_instance,
             "lai-acf": lai_acf, "lai-category": lai_category}


def make_splits(protocol: str, views, **options) -> list[Split]:
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; choose from {', '.join(PROTOCOLS)} (or cross-style)")
    return PROTOCOLS[protocol](views, **options)




def _label(view, task: str) -> str:
    return view.category if task == "category" else view.instance


def check_split(split: Split, views, *, where: str = "", need_test: bool = True) -> None:
    """ValueError, naming ``where`` (a store) and the split, when ``split`` cannot measure anything:
    no test view, a training part of fewer than two classes, or test views of a class the training
    part has no view of (every one of them would be wrong whatever the model). Checked before any
    training, so that a protocol the data cannot hold fails at once and not after the fits.

    Parameters
    ----------
    split : Split
        One split of :func:`make_splits` over ``views``.
    views : sequence of view records
        Anything with ``category``, ``instance`` and ``video``.
    need_test : bool, default=True
        False: a split without test views passes (``dbn3d train --split`` then only trains).
    """
    name = split.name or "the split"
    at = f"{where} ({name})" if where else name
    task = split.task
    videos = sorted({int(v.video) for v in views})
    if not len(split.test) and need_test:
        hint = ""
        if name.startswith("lai-instance"):
            hint = (f": lai-instance tests on video 2 and trains on videos 1 and 4; the views are of video"
                    f"{'s' if len(videos) > 1 else ''} {', '.join(map(str, videos))}")
        raise ValueError(f"{at}: no test views{hint}")
    train = {_label(views[i], task) for i in split.train}
    unseen = sorted({_label(views[i], task) for i in split.test} - train)
    if unseen:
        one = len(unseen) == 1
        if task == "category":
            why = (f"{'the' if one else 'each'} held-out instance is the only one of its category; category "
                   "recognition needs two or more instances of every category")
        elif name.startswith("lai-instance"):
            why = f"lai-instance trains on videos 1 and 4, and {'it has' if one else 'they have'} views of video 2 only"
        elif name.startswith("lai-acf"):
            why = ("lai-acf holds out two of each object's frame chunks (the thirds of each video), and "
                   f"{'it has' if one else 'they have'} no third chunk left to train on")
        else:
            why = f"every view of {'it' if one else 'them'} is in the test part"
        raise ValueError(f"{at}: {len(unseen)} test {class_noun(task, len(unseen))} without any training view "
                         f"({shown_names(unseen)}): {why}")
    if len(train) < 2:
        raise ValueError(f"{at}: {len(split.train)} training views of {len(train)} {class_noun(task, len(train))}"
                         f"{' (' + ', '.join(sorted(train)) + ')' if train else ''}; a model needs views of two or more")


def task_of(protocol: str) -> str:
    return {"paper-instance": "instance", "paper-category": "category", "lai-instance": "instance",
            "lai-acf": "instance", "lai-category": "category", "cross-style": "category"}[protocol]


def validation_groups(protocol: str, views, indices=None):
    """The group of each view from which a classifier holds out validation data, by the
    protocol's own rule: the video for the leave-sequence-out instance protocols (``lai-instance``,
    ``lai-acf``: a held-out video of each instance), the instance for category protocols with
    unseen test instances (``lai-category``, ``cross-style``: a held-out instance of each
    category), and None (random rows) for the random splits of the paper's protocols.

    ``indices``: the training views (default all). Returns an array of str, or None.
    """
    if protocol not in PROTOCOLS and protocol != "cross-style":
        raise ValueError(f"unknown protocol {protocol!r}; choose from {', '.join(PROTOCOLS)} (or cross-style)")
    if protocol.startswith("paper-"):
        return None
    return task_groups(task_of(protocol), views, indices)


def task_groups(task: str, views, indices=None):
    """Validation groups when training on all views of a task: the video of each view for
    ``"instance"`` (held-out sequences), its instance for ``"category"`` (held-out objects)."""
    key = {"instance": "video", "category": "instance"}.get(task)
    if key is None:
        raise ValueError(f"task must be 'instance' or 'category', got {task!r}")
    idx = range(len(views)) if indices is None else indices
    return np.array([str(getattr(views[i], key)) for i in idx])


# ------------------------------------------------------------------- scikit-learn splitters
class ProtocolSplit:
    """A protocol as a scikit-learn cross-validation splitter, so that ``cross_val_score`` and
    ``GridSearchCV`` over a :class:`~dbn3d.pipeline.Recognizer` are honest: no view of a test
    video (or a test instance) is ever trained on.

    Parameters
    ----------
    protocol : str
        A name of :data:`PROTOCOLS`.
    views : sequence of view records
        The views in the order of the ``X`` given to ``split`` (anything with ``category``,
        ``instance``, ``video`` and ``frame``, e.g. :func:`dbn3d.datasets.washington.scan`).
    **options
        The protocol's options (``seed``, ``n_trials``, ``trials``, ...).

    Examples
    --------
    >>> cross_val_score(Recognizer(), clouds, labels, cv=LeaveSequenceOut(views))  # doctest: +SKIP
    """

    def __init__(self, protocol: str, views, **options):
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {protocol!r}; choose from {', '.join(PROTOCOLS)}")
        self.protocol, self.views, self.options = protocol, list(views), options

    def split(self, X=None, y=None, groups=None):
        """Yield (train, test) index arrays, one pair per split of the protocol."""
        if X is not None and len(X) != len(self.views):
            raise ValueError(f"{len(X)} samples but the splitter was made for {len(self.views)} views")
        for s in make_splits(self.protocol, self.views, **self.options):
            yield np.asarray(s.train, dtype=np.int64), np.asarray(s.test, dtype=np.int64)

    def get_n_splits(self, X=None, y=None, groups=None) -> int:
        return len(make_splits(self.protocol, self.views, **self.options))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.protocol!r}, {len(self.views)} views)"


class LeaveSequenceOut(ProtocolSplit):
    """Instance recognition, leave-sequence-out (``lai-instance``: train videos 1 and 4, test 2)."""

    def __init__(self, views):
        super().__init__("lai-instance", views)


class LeaveInstanceOut(ProtocolSplit):
    """Category recognition, leave-one-instance-out (``lai-category``): in each of ``n_trials``
    seeded trials (or the official ``trials``) one instance of every category is held out."""

    def __init__(self, views, *, n_trials: int = 10, seed: int = 0, trials=None):
        super().__init__("lai-category", views, n_trials=n_trials, seed=seed, trials=trials)
