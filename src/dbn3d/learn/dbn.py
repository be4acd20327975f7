"""Deep Belief Network classifier: stacked RBMs, greedy pre-training, fine-tuning (PyTorch).

The network is pre-trained layer by layer, each RBM on the hidden activities of the one below
(Hinton, Osindero and Teh 2006), then refined as a whole:

* ``fine_tune="backprop"``: the RBM weights initialise a feed-forward network with a softmax
  output, trained by minibatch SGD (Nesterov momentum, L2 on the weights, the learning rate
  multiplied by ``learning_rate_decay`` after every epoch) — what nolearn.dbn / gdbn ran;
* ``fine_tune="up-down"``: the contrastive wake-sleep ("up-down") algorithm of Hinton et al.
  (2006): the lower layers get untied recognition and generative weights, the top RBM is joined
  to softmax label units, and each minibatch does a wake pass, CD at the top, a sleep pass and
  the generative / top / recognition updates; classes are read off the top RBM's free energy;
* ``fine_tune="none"``: the pre-trained stack is frozen and only a softmax layer is trained.

References
----------
Hinton, G. E., Osindero, S. and Teh, Y.-W. (2006). A fast learning algorithm for deep belief
nets. Neural Computation 18(7).
Nair, V. and Hinton, G. E. (2010). Rectified linear units improve restricted Boltzmann machines.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import torch
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from ..errors import ModelFormatError
from ._fine_tune import train_epochs, up_down_epochs
from ._networks import FeedForward, UpDown, activate
from ._torch import (
    Batches,
    TorchStateMixin,
    check_memory,
    epoch_progress,
    make_generator,
    resolve_device,
    streaming_moments,
)
from .rbm import RBM, check_finite
from .split import holdout_split

__all__ = ["DBNClassifier", "ModelFormatError"]

# DBNClassifier's defaults (its regularized() preset): values chosen by benchmarks/choose_default.py
# (docs/accuracy.md, "Choosing the default classifier")
# "auto" pre-training rate for Gaussian visible units: GAUSSIAN_PRETRAIN_RATE up to GAUSSIAN_RATE_WIDTH hidden
# units in the first layer, then in proportion to 1 / width (DBNClassifier._pretrain_lr)
GAUSSIAN_PRETRAIN_RATE, GAUSSIAN_RATE_WIDTH = 0.01, 600

# input_dropout="auto": this probability for inputs of more than AUTO_INPUT_DROPOUT_COLUMNS columns
# (CSHOT's 1,344), none for fewer (SHOT's 352, FPFH's 33); docs/accuracy.md, "Real apples and balls"
AUTO_INPUT_DROPOUT = 0.2
AUTO_INPUT_DROPOUT_COLUMNS = 1000


def _signed_sqrt(block: np.ndarray) -> np.ndarray:
    """``sign(x) sqrt(|x|)`` elementwise, in the block's dtype."""
    return np.sign(block) * np.sqrt(np.abs(block))


class DBNClassifier(TorchStateMixin, ClassifierMixin, BaseEstimator):
    """Deep Belief Network classifier with the scikit-learn estimator API.

    The defaults are the Recognizer's default classifier (:meth:`regularized`, the paper's method
    set to generalise to views it has not seen); :meth:`paper` and :meth:`nolearn` are the
    paper's published settings and what nolearn ran.

    Parameters
    ----------
    hidden_layer_sizes : tuple of int, default=(600, 600)
    learning_rate : float, default=0.1
        Fine-tuning learning rate (backprop / softmax layer).
    learning_rate_decay : float, default=0.98
        Factor applied to the learning rate after every fine-tuning epoch.
    epochs : int, default=50
        Fine-tuning epochs (at least 1).
    pretrain_epochs : int, default=10
        Epochs of CD-1 per RBM; 0 skips pre-training.
    pretrain_learning_rate : float or "auto", default="auto"
        Learning rate of pre-training (and of the up-down updates); "auto": 0.1 for Bernoulli
        visible units, 0.01 for Gaussian ones (which diverge above about 0.02 on standardised data)
        with up to 600 hidden units in the first layer, 0.01 x 600 / n with more (a wider first
        layer diverges at 0.01: 1200 units on SHOT). A fit that diverges raises
        :class:`~dbn3d.errors.TrainingDivergedError`.
    momentum : float, default=0.9
    nesterov : bool, default=True
    l2 : float, default=1e-4
        Weight decay (weights only, not biases).
    batch_size : int, default=64
    activation : {"sigmoid", "relu"}, default="sigmoid"
        Hidden units: Bernoulli/logistic, or noisy rectified linear (pre-training) / ReLU.
    visible : {"gaussian", "bernoulli"}, default="gaussian"
        The first RBM's visible units.
    fine_tune : {"backprop", "up-down", "none"}, default="backprop"
    standardize : bool, default=True
        Gaussian visible: z-score the inputs; Bernoulli visible: scale them to [0, 1].
    signed_sqrt : bool, default=False
        Map every input ``x`` to ``sign(x) sqrt(|x|)`` before the scaling: the power
        normalisation of histogram descriptors (Perronnin et al. 2010; RootSIFT, Arandjelovic
        and Zisserman 2012), under which Euclidean geometry is the Hellinger distance between
        histograms. SHOT's bins are cosines and counts near 0 with a few large ones; the square
        root evens their spread, so that rare large bins do not dominate the z-scored inputs.
    init_scale : float or "glorot", default="glorot"
        Standard deviation of the initial weights of layers that are not pre-trained, and of
        each RBM's weights before its pre-training; "glorot": sqrt(2 / (n_in + n_out)) per layer
        (Glorot and Bengio 2010), without which a sigmoid stack of this depth does not train from
        scratch under the paper's schedule, and a short pre-training on few inputs leaves every
        hidden unit near 0.5 whatever the input.
    minibatches : {"shuffle", "replacement"}, default="shuffle"
        Each epoch visits a permutation, or draws n / batch_size minibatches with replacement (gdbn).
    dropout : float, default=0.0
        Fine-tuning (backprop) drops each hidden unit with this probability in every minibatch
        and scales the others by 1 / (1 - p) (Hinton et al. 2012; Srivastava et al. 2014).
    input_dropout : float or "auto", default="auto"
        The same for the input units. ``"auto"``: 0.2 for inputs of more than 1,000 columns
        (CSHOT), 0 for fewer (SHOT, FPFH): on real views of nearly alike objects it lifts CSHOT
        and costs SHOT (docs/accuracy.md).
    label_smoothing : float, default=0.0
        Fine-tuning targets put this mass evenly on all classes (Szegedy et al. 2016): the
        network's per-descriptor posteriors stay away from 0 and 1, so a few confident keypoints
        do not decide a view's product of posteriors alone.
    sparsity_target : float, default=0.0
        Pre-training keeps each hidden unit's mean activation near this target (0: no penalty;
        :class:`~dbn3d.learn.RBM`'s ``sparsity_target``; Lee, Ekanadham and Ng 2008).
    sparsity_cost : float, default=0.1
        The weight of that penalty.
    early_stopping : bool, default=False
        Hold out validation rows of the training data, fine-tune until their error (ties: their
        log-loss) has not improved for ``n_iter_no_change`` epochs (at most ``epochs``), and keep
        the best epoch.
        With ``groups`` passed to :meth:`fit`, the validation rows are one whole group of each
        class (a held-out video for instance tasks, a held-out instance for category tasks:
        the protocols' own rule, so near-duplicate frames never sit on both sides); without,
        a stratified random ``validation_fraction`` of the rows.
    validation_fraction : float, default=0.2
        Share of the rows held out when no ``groups`` are given.
    n_iter_no_change : int, default=5
        Patience of early stopping, in epochs.
    refit : bool, default=True
        After early stopping, fine-tune again from the pre-trained weights on *all* rows for
        the best number of epochs (the validation rows are training data too). False keeps the
        network of the best epoch, trained without the validation rows.
    device : str, default="auto"
    random_state : int, Generator or None
    verbose : int, default=0
        1: one line per epoch (epoch, loss, training error, learning rate, seconds) and a
        progress bar, as nolearn printed; 0: silent.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
    n_features_in_ : int
    coefs_ : list of ndarray
        Weights of the hidden layers and of the output layer, (n_in, n_out) each.
    intercepts_ : list of ndarray
    history_ : list of dict
        Per fine-tuning epoch: epoch, loss, train_error, learning_rate, seconds, and with early
        stopping validation_loss and validation_error.
    best_epoch_ : int
        With early stopping: the fine-tuning epochs kept (the lowest validation error).
    validation_rows_ : ndarray of int
        With early stopping: the indices of the rows of X held out for validation.
    pretrain_history_ : list of dict
        Per RBM epoch: layer, epoch, reconstruction_error, seconds.

    Examples
    --------
    >>> from sklearn.datasets import load_digits
    >>> from dbn3d import DBNClassifier
    >>> X, y = load_digits(return_X_y=True)
    >>> clf = DBNClassifier((64,), epochs=3, pretrain_epochs=1, random_state=0).fit(X, y)
    >>> clf.predict(X[:3]).shape
    (3,)
    """

    _TRANSIENT = ("_net", "_optimizer", "_gen", "_device", "_batches", "_y",
                  "_restored_from", "_rng")

    def __init__(self, hidden_layer_sizes=(600, 600), *, learning_rate=0.1, learning_rate_decay=0.98, epochs=50,
                 pretrain_epochs=10, pretrain_learning_rate="auto", momentum=0.9, nesterov=True, l2=1e-4,
                 batch_size=64, activation="sigmoid", visible="gaussian", fine_tune="backprop", standardize=True,
                 init_scale="glorot", minibatches="shuffle", dropout=0.0, input_dropout="auto", label_smoothing=0.0,
                 sparsity_target=0.0, sparsity_cost=0.1, early_stopping=False, signed_sqrt=False,
                 validation_fraction=0.2, n_iter_no_change=5, refit=True, device="auto", random_state=None,
                 verbose=0):
        self.hidden_layer_sizes = hidden_layer_sizes
        self.learning_rate = learning_rate
        self.learning_rate_decay = learning_rate_decay
        self.epochs = epochs
        self.pretrain_epochs = pretrain_epochs
        self.pretrain_learning_rate = pretrain_learning_rate
        self.momentum = momentum
        self.nesterov = nesterov
        self.l2 = l2
        self.batch_size = batch_size
        self.activation = activation
        self.visible = visible
        self.fine_tune = fine_tune
        self.standardize = standardize
        self.init_scale = init_scale
        self.minibatches = minibatches
        self.dropout = dropout
        self.input_dropout = input_dropout
        self.label_smoothing = label_smoothing
        self.sparsity_target = sparsity_target
        self.sparsity_cost = sparsity_cost
        self.early_stopping = early_stopping
        self.signed_sqrt = signed_sqrt
        self.validation_fraction = validation_fraction
        self.n_iter_no_change = n_iter_no_change
        self.refit = refit
        self.device = device
        self.random_state = random_state
        self.verbose = verbose

    # ------------------------------------------------------------------ presets
    @classmethod
    def paper(cls, **overrides) -> DBNClassifier:
        """The paper's Table 1: two hidden layers of 600, learning rate 0.3, decay 0.9, 50 epochs,
        verbose 1, with greedy pre-training (50 epochs per RBM) as its text describes.

        Table 1 names neither the visible units nor the minibatch. The first RBM has Gaussian
        visible units on z-scored inputs (Hinton 2012's recipe for real-valued data), the
        minibatches hold 16 descriptors. The rate decays by 0.9 an *epoch* (0.036 by epoch
        20), so the number of updates an epoch decides how far fine-tuning gets: with 64 a
        minibatch, scikit-learn's 300 three-blob points (5 updates an epoch) stay at chance, with 16
        they are fitted. Bernoulli visible units on [0, 1]-scaled inputs learn nothing from
        inputs as few as those blobs' two and leave the second RBM's units off. On the real apples
        and balls (SHOT, three seeds) these settings are 4-5 points above Bernoulli units with 64 a
        minibatch (docs/accuracy.md, "Choosing the default classifier").
        """
        params = dict(hidden_layer_sizes=(600, 600), learning_rate=0.3, learning_rate_decay=0.9, epochs=50,
                      pretrain_epochs=50, activation="sigmoid", visible="gaussian", batch_size=16,
                      fine_tune="backprop", input_dropout=0.0, verbose=1)
        return cls(**{**params, **overrides})

    @classmethod
    def nolearn(cls, **overrides) -> DBNClassifier:
        """What nolearn 0.6's ``DBN([n, 600, 600, k], learn_rates=0.3, learn_rate_decays=0.9,
        epochs=50, verbose=1)`` ran: no pre-training, ReLU hidden units, N(0, 0.05^2) weights,
        Nesterov momentum 0.9, L2 1e-4, minibatches of 64 drawn with replacement, and the inputs
        as given (nolearn did not rescale them: give it values in [0, 1], as SHOT's are)."""
        params = dict(hidden_layer_sizes=(600, 600), learning_rate=0.3, learning_rate_decay=0.9, epochs=50,
                      pretrain_epochs=0, activation="relu", init_scale=0.05, momentum=0.9, nesterov=True,
                      l2=1e-4, batch_size=64, minibatches="replacement", fine_tune="backprop", standardize=False,
                      input_dropout=0.0, verbose=1)
        return cls(**{**params, **overrides})

    @classmethod
    def regularized(cls, **overrides) -> DBNClassifier:
        """The paper's method (greedy RBM pre-training, then backprop fine-tuning) set to
        generalise to views and objects it has not seen; the Recognizer's default classifier, and
        ``DBNClassifier()``'s defaults.

        What differs from :meth:`paper`: Gaussian-Bernoulli RBMs on standardised inputs (Hinton
        2012's recipe for real-valued data; Bernoulli units on [0, 1]-scaled SHOT under-fit), 10
        pre-training epochs at rate 0.01 (``"auto"``: less for a first layer over 600 units),
        fine-tuning at rate 0.1 decayed by 0.98 an epoch (the paper's 0.3 x 0.9 per epoch is 0.0015
        by epoch 50). The inputs are z-scored as they are: square-rooting them first
        (``signed_sqrt=True``, the power normalisation of histograms) costs 1.5-2.3 points on real
        views of nearly alike objects, SHOT and CSHOT, over ten seeds.
        Hidden dropout and early stopping are off: each helps on new objects of known categories
        and costs on new views of known objects, which real instance recognition decides. Input
        dropout is ``"auto"``: 0.2 on CSHOT-sized inputs (over 1,000 columns), where on real views
        of nearly alike objects it lifts every seed, none on SHOT-sized ones, where it costs
        (``Recognizer(classifier_grid="auto")`` chooses it on held-out views instead). Every
        choice is measured in docs/accuracy.md, "Real apples and balls" and "Choosing the default
        classifier".
        """
        return cls(**overrides)

    # --------------------------------------------------------------- validation
    def _check_params(self):
        sizes = self.hidden_layer_sizes
        if isinstance(sizes, int | np.integer):
            sizes = (int(sizes),)
        sizes = tuple(int(s) for s in sizes)
        if not sizes or min(sizes) < 1:
            raise ValueError(f"hidden_layer_sizes must hold positive integers, got {self.hidden_layer_sizes!r}")
        choices = {"activation": ("sigmoid", "relu"), "visible": ("gaussian", "bernoulli"),
                   "fine_tune": ("backprop", "up-down", "none"), "minibatches": ("shuffle", "replacement")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if int(self.epochs) < 1:  # no fine-tuning epoch leaves the output layer at its random initial weights
            raise ValueError(f"epochs must be >= 1, got {self.epochs!r}")
        if int(self.pretrain_epochs) < 0:
            raise ValueError(f"pretrain_epochs must be >= 0, got {self.pretrain_epochs!r}")
        if int(self.batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate!r}")
        for name in ("dropout", "input_dropout", "label_smoothing", "sparsity_target"):
            if name == "input_dropout" and isinstance(self.input_dropout, str):
                if self.input_dropout == "auto":
                    continue
                raise ValueError(f"input_dropout must be a number in [0, 1) or 'auto', got {self.input_dropout!r}")
            if not 0.0 <= float(getattr(self, name)) < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)!r}")
        if not float(self.sparsity_cost) >= 0.0:
            raise ValueError(f"sparsity_cost must be >= 0, got {self.sparsity_cost!r}")
        if not 0.0 < float(self.validation_fraction) < 1.0:
            raise ValueError(f"validation_fraction must be in (0, 1), got {self.validation_fraction!r}")
        if int(self.n_iter_no_change) < 1:
            raise ValueError(f"n_iter_no_change must be >= 1, got {self.n_iter_no_change!r}")
        if self.fine_tune == "up-down" and self.activation != "sigmoid":
            raise ValueError("fine_tune='up-down' needs activation='sigmoid' (binary stochastic units)")
        return sizes

    def _validate_xy(self, X, y, reset):
        X, y = validate_data(self, X, y, reset=reset, dtype=[np.float32, np.float64], ensure_min_samples=1)
        check_classification_targets(y)
        return X, y

    # ------------------------------------------------------------ input scaling
    def _fit_scaling(self, X):
        d = X.shape[1]
        self.input_offset_ = np.zeros(d, np.float32)
        self.input_scale_ = np.ones(d, np.float32)
        if self.standardize:
            mean, std, lo, hi = streaming_moments(X, transform=_signed_sqrt if self.signed_sqrt else None)
            if self.visible == "gaussian":
                self.input_offset_, spread = mean, std
            else:
                self.input_offset_, spread = lo, hi - lo
            self.input_scale_ = np.where(spread > 1e-8, spread, 1.0).astype(np.float32)
            self.input_offset_ = self.input_offset_.astype(np.float32)

    def _input_transform(self):
        """The input mapping of ``_scale``; None (X used as it is, no copy) when there is none."""
        return self._scale if self.standardize or self.visible == "bernoulli" or self.signed_sqrt else None

    def _scale(self, block: np.ndarray) -> np.ndarray:
        if self.signed_sqrt:
            block = _signed_sqrt(block)
        out = (block - self.input_offset_) / self.input_scale_
        return np.clip(out, 0.0, 1.0) if self.visible == "bernoulli" else out

    # ---------------------------------------------------------------- training
    def _setup(self, X, y, sizes):
        self._device = resolve_device(self.device)
        self._rng, self._gen = make_generator(self.random_state, self._device)
        self.classes_, y_idx = np.unique(y, return_inverse=True)
        if len(self.classes_) < 2:
            raise ValueError(f"DBNClassifier needs samples of at least 2 classes, got 1 class ({self.classes_[0]!r})")
        self._fit_scaling(X)
        self._batches = Batches(X, self._device, self._input_transform())
        self._y = torch.from_numpy(y_idx.astype(np.int64)).to(self._device)
        self.history_ = []
        self.pretrain_history_ = []
        return y_idx

    def _pretrain_lr(self) -> float:
        if self.pretrain_learning_rate == "auto":
            if self.visible == "bernoulli":
                return 0.1
            # a Gaussian visible unit's reconstruction sums over every hidden unit, so one step moves it in
            # proportion to their number: 0.01 up to 600 of them (measured stable), then 0.01 x 600 / n
            # (1200 hidden units diverged at 0.01 on SHOT and trained at 0.005; 2400 at 0.0025)
            first = self._check_params()[0]
            return GAUSSIAN_PRETRAIN_RATE * min(1.0, GAUSSIAN_RATE_WIDTH / first)
        return float(self.pretrain_learning_rate)

    def _pretrain(self, sizes, labels_on_top=False):
        """Greedy layer-wise RBMs; returns (weights, hidden biases, visible biases) per layer."""
        layers = []
        lr = self._pretrain_lr()
        n_in = self.n_features_in_
        data = self._batches
        progress = epoch_progress(len(sizes) * int(self.pretrain_epochs), self.verbose, "pre-training")
        for i, n_out in enumerate(sizes):
            top_with_labels = labels_on_top and i == len(sizes) - 1
            visible = self.visible if i == 0 else ("gaussian" if self.activation == "relu" else "bernoulli")
            rbm = RBM(n_out, visible=visible, hidden="relu" if self.activation == "relu" else "bernoulli",
                      learning_rate=lr, momentum=0.5, l2=self.l2, sparsity_target=self.sparsity_target,
                      sparsity_cost=self.sparsity_cost, batch_size=self.batch_size, epochs=self.pretrain_epochs,
                      init_scale=self.init_scale, device=str(self._device))
            rbm.start(n_in + (len(self.classes_) if top_with_labels else 0), device=self._device, rng=self._rng,
                      gen=self._gen)
            below = layers[:]
            with torch.no_grad():
                for epoch in range(int(self.pretrain_epochs)):
                    start = time.perf_counter()
                    errors = []
                    for idx in data.epoch(int(self.batch_size), self._rng):
                        # the first layer reads its minibatch straight into the step's buffer
                        v = rbm.batch(data, idx) if not below and not top_with_labels else data.take(idx)
                        v = self._up(v, below)
                        if top_with_labels:
                            v = torch.cat([v, self._one_hot(self._y[torch.from_numpy(idx).to(self._device)])], 1)
                        errors.append(rbm.step(v, lr))
                    error = float(torch.stack(errors).mean()) if errors else 0.0
                    check_finite(error, "DBN", epoch + 1, lr, "pretrain_learning_rate",
                                 f"pre-training layer {i + 1}/{len(sizes)} ({n_out} hidden units, {visible} visible)")
                    self.pretrain_history_.append({"layer": i, "epoch": epoch + 1, "reconstruction_error": error,
                                                   "seconds": time.perf_counter() - start})
                    if self.verbose:
                        progress.update(1)
                        progress.write(f"[DBN] pre-training layer {i + 1}/{len(sizes)} epoch {epoch + 1}/"
                                       f"{self.pretrain_epochs}: reconstruction error {error:.4f}", file=sys.stdout)
            layers.append(rbm.weights())
            n_in = n_out
        progress.close()
        return layers

    def _up(self, v, layers):
        for w, c, _ in layers:
            v = activate(v @ w + c, self.activation)
        return v

    def _one_hot(self, idx):
        return torch.nn.functional.one_hot(idx, len(self.classes_)).to(torch.float32)

    def _feed_forward(self, sizes, pretrained) -> FeedForward:
        return FeedForward.build(self.n_features_in_, sizes, len(self.classes_), pretrained,
                                 init_scale=self.init_scale, device=self._device, **self._network_options())

    def _network_options(self) -> dict:
        """What a FeedForward takes from the estimator, built or restored."""
        return {"gen": self._gen, "activation": self.activation, "dropout": float(self.dropout),
                "input_dropout": self._input_dropout()}

    def _input_dropout(self) -> float:
        """``input_dropout`` with ``"auto"`` resolved for this model's number of inputs."""
        if isinstance(self.input_dropout, str):
            return AUTO_INPUT_DROPOUT if self.n_features_in_ > AUTO_INPUT_DROPOUT_COLUMNS else 0.0
        return float(self.input_dropout)

    def _fine_tune(self, sizes, pretrained, n_epochs, **kw):
        """Backprop (or the softmax layer only) on a new :class:`FeedForward` network."""
        self._net = self._feed_forward(sizes, pretrained)
        self._optimizer = self._make_optimizer()
        self._lr = train_epochs(self, n_epochs, self._batches, self._y, self._optimizer, float(self.learning_rate),
                                      **kw)

    def _make_optimizer(self):
        return self._net.optimizer(learning_rate=self.learning_rate, momentum=self.momentum, nesterov=self.nesterov,
                                   l2=self.l2, frozen=self.fine_tune == "none", device=self._device)

    # ------------------------------------------------------------------ public
    def fit(self, X, y, groups=None):
        """Pre-train (unless ``pretrain_epochs == 0``) and fine-tune on X (n_samples, n_features).

        X may be a NumPy memmap: minibatches are then read from it, never the whole array.
        ``groups`` (n_samples,), optional: the group of each row (its video, its instance), from
        which early stopping holds out one whole group per class.
        """
        sizes = self._check_params()
        X, y = self._validate_xy(X, y, reset=True)
        check_memory(X.shape[1], sizes, len(np.unique(y)))
        y_idx = self._setup(X, y, sizes)
        up_down = self.fine_tune == "up-down"
        pretrained = self._pretrain(sizes, labels_on_top=up_down) if self.pretrain_epochs > 0 else None
        if up_down:
            if pretrained is None:
                raise ValueError("fine_tune='up-down' needs pre-training (pretrain_epochs >= 1)")
            up_down_epochs(self, pretrained)
        else:
            rows = validation = None
            if self.early_stopping:
                rows, self.validation_rows_ = holdout_split(y_idx, groups, fraction=float(self.validation_fraction),
                                                            rng=self._rng)
                validation = self.validation_rows_
            self._fine_tune(sizes, pretrained, int(self.epochs), rows=rows, validation=validation)
            if self.early_stopping and self.refit:  # the same number of epochs again, now on every row
                self._fine_tune(sizes, pretrained, self.best_epoch_, epoch0=len(self.history_))
        self._export()
        self._batches = None
        return self

    def partial_fit(self, X, y, classes=None):
        """One epoch of backprop fine-tuning on (X, y); the first call fixes ``classes``
        (required then) and the input scaling, and starts from random weights."""
        sizes = self._check_params()
        first = not hasattr(self, "classes_")
        X, y = self._validate_xy(X, y, reset=first)
        if first:
            if classes is None:
                raise ValueError("classes must be passed on the first call to partial_fit")
            classes = np.unique(np.asarray(classes))
            if len(classes) < 2:
                raise ValueError("classes must hold at least 2 classes")
            self._device = resolve_device(self.device)
            self._rng, self._gen = make_generator(self.random_state, self._device)
            self.classes_ = classes
            self._fit_scaling(X)
            self.history_, self.pretrain_history_ = [], []
            self._net = self._feed_forward(sizes, None)
            self._optimizer = self._make_optimizer()
            self._lr = float(self.learning_rate)
        else:
            self._restore()
            if getattr(self, "_optimizer", None) is None:
                self._optimizer = self._make_optimizer()
            if classes is not None and not np.array_equal(np.unique(np.asarray(classes)), self.classes_):
                raise ValueError(f"classes {classes!r} differ from those of the first call {self.classes_!r}")
        unseen = np.setdiff1d(np.unique(y), self.classes_)
        if len(unseen):
            raise ValueError(f"y holds labels not in classes_: {unseen.tolist()!r}")
        batches = Batches(X, self._device, self._input_transform())
        y_idx = torch.from_numpy(np.searchsorted(self.classes_, y).astype(np.int64)).to(self._device)
        self._lr = train_epochs(self, 1, batches, y_idx, self._optimizer, self._lr, epoch0=len(self.history_))
        self._export()
        return self

    def _export(self):
        """The public attributes from the live network."""
        if isinstance(self._net, UpDown):
            self.coefs_, self.intercepts_, self.label_bias_ = self._net.arrays()
        else:
            self.coefs_, self.intercepts_ = self._net.arrays()
        self._restored_from = self.coefs_  # the tensors are live: predict changes no attribute

    def _restore(self):
        """The network from the public attributes (after clone, unpickle or load)."""
        if getattr(self, "_restored_from", None) is self.coefs_:
            return
        self._device = resolve_device(self.device)
        if not hasattr(self, "_rng"):
            self._rng, self._gen = make_generator(self.random_state, self._device)
        if self.fine_tune == "up-down":
            self._net = UpDown.from_arrays(self.coefs_, self.intercepts_, self.label_bias_, len(self.classes_),
                                           self._device)
        else:
            self._net = FeedForward.from_arrays(self.coefs_, self.intercepts_, self._device,
                                                **self._network_options())
            self._optimizer = None  # made by partial_fit: building torch's SGD imports torch._dynamo (seconds)
            self._lr = float(self.learning_rate) * float(self.learning_rate_decay) ** len(getattr(self, "history_", []))
        self._restored_from = self.coefs_

    def predict_proba(self, X):
        """Class probabilities, shape (n_samples, n_classes), columns in ``classes_`` order."""
        check_is_fitted(self, "coefs_")
        X = validate_data(self, X, reset=False, dtype=[np.float32, np.float64])
        self._restore()
        return self._net.proba(Batches(X, self._device, self._input_transform()))

    def predict_log_proba(self, X):
        """Log of :meth:`predict_proba`."""
        with np.errstate(divide="ignore"):
            return np.log(self.predict_proba(X))

    def predict(self, X):
        """The most probable class of each sample."""
        proba = self.predict_proba(X)  # checks that fit ran
        return self.classes_[np.argmax(proba, axis=1)]



    # ------------------------------------------------------------- save / load
    def save(self, path) -> None:
        """Write the fitted model to one ``.safetensors`` file, atomically.

        Tensors: the layers' weights and biases, the input scaling. Metadata (JSON): the
        parameters, the classes and a SHA-256 of the tensor data and the metadata
        (:mod:`dbn3d.learn.persist`). No pickle is involved.
        """
        from ._dbn_file import write_dbn

        check_is_fitted(self, "coefs_")
        write_dbn(self, path)

    @classmethod
    def load(cls, path) -> DBNClassifier:
        """Read a model written by :meth:`save`. Never executes code from the file.

        Raises
        ------
        ModelFormatError
            If the file is missing, truncated, tampered with or of another format/version.
        """
        from ._dbn_file import read_dbn

        return read_dbn(cls, path)
