"""Restricted Boltzmann Machines trained by contrastive divergence (PyTorch backend).

Units: Bernoulli or Gaussian (unit variance) visible units; Bernoulli or noisy rectified
linear hidden units (Nair & Hinton 2010, as gdbn uses them). Training: CD-k (Hinton 2002) or
persistent CD (Tieleman 2008), minibatch SGD with momentum, L2 weight decay and, optionally, a
sparsity target for the hidden units (Lee, Ekanadham and Ng 2008; Hinton 2010, section 11).

Energies (visible v, hidden h, weights W, visible bias b, hidden bias c):

* Bernoulli visible: E = -b.v - c.h - v W h
* Gaussian visible (sigma = 1): E = |v - b|^2 / 2 - c.h - v W h

Free energy F(v) = -log sum_h exp(-E(v, h)): the hidden term is -sum_j softplus(x_j) for
Bernoulli hidden units, x = c + v W; for rectified linear units, which stand for infinitely
many tied binary units with offsets -0.5, -1.5, ... (Nair & Hinton), it is
-sum_j sum_{i>=1} softplus(x_j - i + 0.5), summed until the terms vanish.

References
----------
Hinton, G. E. (2002). Training products of experts by minimizing contrastive divergence.
Tieleman, T. (2008). Training RBMs using approximations to the likelihood gradient.
Nair, V. and Hinton, G. E. (2010). Rectified linear units improve RBMs.
Lee, H., Ekanadham, C. and Ng, A. Y. (2008). Sparse deep belief net model for visual area V2.
Hinton, G. E. (2010). A practical guide to training restricted Boltzmann machines. UTML TR 2010-003.
"""

from __future__ import annotations

import numpy as np
import torch
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from ..errors import TrainingDivergedError
from ._sampling import BernoulliSampler
from ._torch import Batches, TorchStateMixin, make_generator, resolve_device, streaming_moments

__all__ = ["RBM"]

_RELU_TERMS = 64  # copies of the tied binary unit summed in the ReLU free energy
_SPARSITY_DECAY = 0.95  # of the running mean activation q of each hidden unit (Hinton 2010: 0.9-0.99)


def check_finite(error: float, model: str, epoch: int, lr: float, setting: str, stage: str = "") -> None:
    """Raise :class:`~dbn3d.errors.TrainingDivergedError` when an epoch's loss or reconstruction
    error is not finite: the weights are NaN or infinite from then on, and every prediction would
    be NaN. ``setting`` names the learning rate to lower; ``stage`` where it happened."""
    if not np.isfinite(error):
        where = f" in {stage}" if stage else ""
        raise TrainingDivergedError(
            f"the {model} diverged{where} at epoch {epoch} (learning rate {lr:.3g}): its error is {error}; "
            f"use a lower {setting} (for example {lr / 4:.3g}) or fewer hidden units")


class RBM(TorchStateMixin, TransformerMixin, BaseEstimator):
    """Restricted Boltzmann Machine with Bernoulli/Gaussian visible and Bernoulli/ReLU hidden units.

    Parameters
    ----------
    n_hidden : int
        Number of hidden units.
    visible : {"bernoulli", "gaussian"}, default="bernoulli"
        Bernoulli units expect inputs in [0, 1]; Gaussian units real values, standardised to
        zero mean and unit variance inside ``fit`` (``mean_``, ``scale_``).
    hidden : {"bernoulli", "relu"}, default="bernoulli"
    k : int, default=1
        Gibbs steps of CD-k.
    persistent : bool, default=False
        Persistent CD: the negative chain continues across minibatches.
    learning_rate : float, default=0.01
    momentum : float, default=0.5
    l2 : float, default=1e-4
        Weight decay on W.
    sparsity_target : float, default=0.0
        Target mean activation p of each hidden unit, in (0, 1); 0 for no sparsity penalty. Each
        step keeps a running mean q of every hidden unit's activation (decay 0.95) and moves its
        bias and incoming weights by ``sparsity_cost * (p - q)`` (per unit of input for the
        weights): the gradient of the cross-entropy between p and q (Hinton 2010, section 11.2).
    sparsity_cost : float, default=0.1
        Weight of the sparsity penalty against the CD gradient, >= 0.
    batch_size : int, default=64
    epochs : int, default=10
    init_scale : float or "glorot", default=0.01
        Standard deviation of the initial weights: 0.01 (Hinton 2010, section 8), or "glorot",
        ``sqrt(2 / (n_visible + n_hidden))`` (Glorot and Bengio 2010, the scale of the
        deeplearning.net DBN tutorial's RBMs): 0.01 carries almost nothing of a few inputs to the
        hidden units (2 inputs x 0.01: every hidden unit near 0.5 for every input), and a short
        pre-training does not grow it.
    random_state : int, Generator or None
    device : str, default="auto"
        ``"auto"`` uses CUDA when present, else the CPU.
    verbose : int, default=0
        1 prints the reconstruction error after every epoch.

    Attributes
    ----------
    components_ : ndarray of shape (n_hidden, n_features)
        Weights W (transposed, as scikit-learn's BernoulliRBM).
    intercept_hidden_ : ndarray of shape (n_hidden,)
    intercept_visible_ : ndarray of shape (n_features,)
    mean_, scale_ : ndarray of shape (n_features,)
        Input standardisation (identity for Bernoulli visible units).
    n_features_in_ : int

    Examples
    --------
    >>> import numpy as np
    >>> from dbn3d import RBM
    >>> X = (np.random.default_rng(0).random((200, 16)) > 0.5).astype(np.float32)
    >>> rbm = RBM(8, epochs=2, random_state=0).fit(X)
    >>> rbm.transform(X).shape
    (200, 8)
    """

    _TRANSIENT = ("_W", "_b", "_c", "_W_prev", "_vel_b", "_vel_c", "_chain", "_workspaces", "_sampler", "_gen",
                  "_device", "_q")

    def __init__(self, n_hidden: int = 256, *, visible: str = "bernoulli", hidden: str = "bernoulli", k: int = 1,
                 persistent: bool = False, learning_rate: float = 0.01, momentum: float = 0.5, l2: float = 1e-4,
                 sparsity_target: float = 0.0, sparsity_cost: float = 0.1, batch_size: int = 64, epochs: int = 10,
                 init_scale=0.01, random_state=None, device: str = "auto", verbose: int = 0):
        self.n_hidden = n_hidden
        self.visible = visible
        self.hidden = hidden
        self.k = k
        self.persistent = persistent
        self.learning_rate = learning_rate
        self.momentum = momentum
        self.l2 = l2
        self.sparsity_target = sparsity_target
        self.sparsity_cost = sparsity_cost
        self.batch_size = batch_size
        self.epochs = epochs
        self.init_scale = init_scale
        self.random_state = random_state
        self.device = device
        self.verbose = verbose

    # --------------------------------------------------------------- validation
    def _check_params(self):
        if self.visible not in ("bernoulli", "gaussian"):
            raise ValueError(f"visible must be 'bernoulli' or 'gaussian', got {self.visible!r}")
        if self.hidden not in ("bernoulli", "relu"):
            raise ValueError(f"hidden must be 'bernoulli' or 'relu', got {self.hidden!r}")
        for name in ("n_hidden", "k", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if int(self.epochs) < 0:
            raise ValueError(f"epochs must be >= 0, got {self.epochs!r}")
        if not 0.0 <= float(self.sparsity_target) < 1.0:
            raise ValueError(f"sparsity_target must be in [0, 1), got {self.sparsity_target!r}")
        if not float(self.sparsity_cost) >= 0.0:
            raise ValueError(f"sparsity_cost must be >= 0, got {self.sparsity_cost!r}")
        if self.init_scale != "glorot" and not (isinstance(self.init_scale, int | float | np.floating)
                                                 and float(self.init_scale) > 0):
            raise ValueError(f"init_scale must be 'glorot' or a positive number, got {self.init_scale!r}")

    def _validate(self, X, reset):
        return validate_data(self, X, reset=reset, dtype=[np.float32, np.float64], ensure_min_samples=1)

    # ------------------------------------------------------------- the algebra
    def _init_state(self, X):
        device = resolve_device(self.device)
        rng, gen = make_generator(self.random_state, device)
        d = X.shape[1]
        if self.visible == "gaussian":
            mean, std, _, _ = streaming_moments(X)
            self.mean_ = mean.astype(np.float32)
            self.scale_ = np.where(std > 1e-8, std, 1.0).astype(np.float32)
        else:
            self.mean_ = np.zeros(d, np.float32)
            self.scale_ = np.ones(d, np.float32)
        self._setup(d, device, rng, gen)

    def _setup(self, n_features: int, device: torch.device, rng: np.random.Generator, gen: torch.Generator):
        """Fresh parameters (W ~ N(0, init_scale^2), zero biases) and training state for
        ``n_features`` inputs on ``device``; the DBN calls it for each layer it pre-trains."""
        self._device, self._rng, self._gen = device, rng, gen
        scale = np.sqrt(2.0 / (n_features + int(self.n_hidden))) if self.init_scale == "glorot" else self.init_scale
        self._W = torch.randn(n_features, int(self.n_hidden), generator=gen, device=device) * float(scale)
        self._b = torch.zeros(n_features, device=device)
        self._c = torch.zeros(int(self.n_hidden), device=device)
        self._reset_training_state()

    def _reset_training_state(self):
        """Momentum, the persistent chain, the step buffers and the sampler's counter.

        Heavy-ball momentum on W is kept as the previous weights instead of a velocity:
        W_t = W_{t-1} + v_t with v_t = m v_{t-1} + (lr/n) G_t - lr l2 W_{t-1} is the same as
        W_t = (1 + m - lr l2) W_{t-1} - m W_{t-2} + (lr/n) G_t, whose gradient term and
        ``-m W_{t-2}`` one matrix product writes in place, leaving one pass over W per step
        instead of two (none without momentum).
        """
        self._W_prev = self._W.clone() if self.momentum else None
        self._vel_b = torch.zeros_like(self._b)
        self._vel_c = torch.zeros_like(self._c)
        self._chain = None
        self._q = None
        self._workspaces = {}
        self._sampler = BernoulliSampler(int(self._rng.integers(0, 2**63 - 1)), self._gen)

    def _input_transform(self):
        """The standardisation for Gaussian units; None (no copy of X) for Bernoulli units."""
        return self._standardize if self.visible == "gaussian" else None

    def _standardize(self, block: np.ndarray) -> np.ndarray:
        return (block - self.mean_) / self.scale_

    def _mean_hiddens(self, v: torch.Tensor) -> torch.Tensor:
        x = v @ self._W + self._c
        return torch.sigmoid(x) if self.hidden == "bernoulli" else torch.relu(x)

    def _hiddens_into(self, v: torch.Tensor, mean: torch.Tensor, sample: torch.Tensor | None):
        """E[h | v] into ``mean`` and, when ``sample`` is given, a draw of h into it."""
        if self.hidden == "bernoulli":
            torch.addmm(self._c, v, self._W, out=mean).sigmoid_()
            if sample is not None:
                self._sampler.sample(mean, sample)
            return
        # noisy ReLU: max(0, x + N(0, sigmoid(x))), mean max(0, x)
        x = torch.addmm(self._c, v, self._W)
        torch.clamp(x, min=0.0, out=mean)
        if sample is not None:
            noise = torch.randn(x.shape, generator=self._gen, device=x.device) * torch.sigmoid(x).sqrt()
            torch.clamp(x.add_(noise), min=0.0, out=sample)

    def _mean_visibles(self, h: torch.Tensor) -> torch.Tensor:
        x = h @ self._W.T + self._b
        return torch.sigmoid(x) if self.visible == "bernoulli" else x

    def _free_energy(self, v: torch.Tensor) -> torch.Tensor:
        x = v @ self._W + self._c
        if self.visible == "bernoulli":
            visible_term = -(v @ self._b)
        else:
            visible_term = 0.5 * ((v - self._b) ** 2).sum(dim=1)
        if self.hidden == "bernoulli":
            hidden_term = torch.nn.functional.softplus(x).sum(dim=1)
        else:
            offsets = torch.arange(_RELU_TERMS, device=x.device, dtype=x.dtype) + 0.5
            hidden_term = torch.nn.functional.softplus(x.unsqueeze(-1) - offsets).sum(dim=(1, 2))
        return visible_term - hidden_term

    def _workspace(self, n: int):
        """Buffers of a step on n samples: V = [v0; vk] (2n, d), H = [h0; hk] means (2n, h),
        S a hidden sample (n, h); kept per batch size (the last batch of an epoch is smaller)."""
        ws = self._workspaces.get(n)
        if ws is None:
            d, h = self._W.shape
            dev = self._W.device
            ws = (torch.empty(2 * n, d, device=dev), torch.empty(2 * n, h, device=dev), torch.empty(n, h, device=dev))
            if len(self._workspaces) > 2:
                self._workspaces.clear()
            self._workspaces[n] = ws
        return ws

    def _cd_step(self, v0: torch.Tensor, lr: float) -> torch.Tensor:
        """One CD-k / PCD update on the minibatch v0 (n, d); returns the summed squared
        reconstruction error of its negative phase as a 0-d tensor (no device sync).

        Four matrix products for CD-1: E[h|v0], E[v|h0], E[h|v1], and the gradient
        [v0; v1]^T [h0; -h1] in one product that also applies the momentum (see
        ``_reset_training_state``). Every buffer is preallocated; the last Gibbs sample of
        CD-k, never used, is not drawn.
        """
        n = v0.shape[0]
        V, H, S = self._workspace(n)
        v_pos, v_neg, h_pos, h_neg = V[:n], V[n:], H[:n], H[n:]
        if v0.data_ptr() != v_pos.data_ptr():
            v_pos.copy_(v0)
        if self.persistent and (self._chain is None or self._chain.shape[0] != n):
            self._hiddens_into(v_pos, h_pos, S)
            self._chain = S.clone()
        else:
            self._hiddens_into(v_pos, h_pos, None if self.persistent else S)
        h = self._chain if self.persistent else S
        k = int(self.k)
        for step in range(k):
            torch.addmm(self._b, h, self._W.T, out=v_neg)
            if self.visible == "bernoulli":
                v_neg.sigmoid_()
            last = step == k - 1
            self._hiddens_into(v_neg, h_neg, h if (self.persistent or not last) else None)
        diff = v_pos - v_neg
        error = diff.square().sum() / n
        grad_b = diff.sum(dim=0)
        grad_c = h_pos.sum(dim=0) - h_neg.sum(dim=0)
        h_neg.neg_()
        m, decay, alpha = float(self.momentum), lr * float(self.l2), lr / n
        if self._W_prev is None:  # plain SGD: W <- (1 - lr l2) W + (lr/n) G, all inside the product
            torch.addmm(self._W, V.T, H, beta=1.0 - decay, alpha=alpha, out=self._W)
        else:
            torch.addmm(self._W_prev, V.T, H, beta=-m, alpha=alpha, out=self._W_prev)
            self._W_prev.add_(self._W, alpha=1.0 + m - decay)
            self._W, self._W_prev = self._W_prev, self._W
        if float(self.sparsity_target) > 0.0 and float(self.sparsity_cost) > 0.0:
            q = h_pos.mean(dim=0)  # V and H's positive half are not touched by the weight update
            if self._q is None:
                self._q = q.clone()
            else:
                self._q.mul_(_SPARSITY_DECAY).add_(q, alpha=1.0 - _SPARSITY_DECAY)
            penalty = (float(self.sparsity_target) - self._q) * float(self.sparsity_cost)
            grad_c.add_(penalty, alpha=float(n))  # scaled back by alpha = lr / n below
            self._W.addr_(v_pos.mean(dim=0), penalty, alpha=lr)
        self._vel_b.mul_(m).add_(grad_b, alpha=alpha)
        self._vel_c.mul_(m).add_(grad_c, alpha=alpha)
        self._b.add_(self._vel_b)
        self._c.add_(self._vel_c)
        return error

    def _take(self, batches: Batches, idx: np.ndarray) -> torch.Tensor:
        """The minibatch rows, read straight into the step's v0 buffer."""
        return batches.take(idx, out=self._workspace(len(idx))[0][:len(idx)])

    # --------------------------------------------------- batch API (a DBN's layer-wise training)
    def start(self, n_features: int, *, device: torch.device, rng: np.random.Generator,
              gen: torch.Generator) -> RBM:
        """Begin training from fresh parameters on inputs of ``n_features`` that the caller has
        already scaled (no standardisation of the RBM's own), drawing from the caller's
        generators: how :class:`~dbn3d.learn.DBNClassifier` pre-trains each layer on the
        outputs of the layers below. Then :meth:`batch` and :meth:`step` per minibatch."""
        self._check_params()
        self.n_features_in_ = int(n_features)
        self.mean_ = np.zeros(self.n_features_in_, np.float32)
        self.scale_ = np.ones(self.n_features_in_, np.float32)
        self._setup(self.n_features_in_, device, rng, gen)
        return self

    def batch(self, batches: Batches, idx: np.ndarray) -> torch.Tensor:
        """The rows ``idx`` of ``batches``, read straight into the next step's input buffer."""
        return self._take(batches, idx)

    def step(self, v: torch.Tensor, learning_rate: float | None = None) -> torch.Tensor:
        """One CD-k / PCD update on the minibatch ``v`` (n, n_features), at ``learning_rate``
        (default: the estimator's); returns its reconstruction error as a 0-d tensor."""
        return self._cd_step(v, float(self.learning_rate if learning_rate is None else learning_rate))

    def weights(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Copies of the current (W (n_features, n_hidden), hidden bias, visible bias)."""
        return self._W.clone(), self._c.clone(), self._b.clone()

    def _sync(self):
        self.components_ = self._W.T.detach().cpu().numpy().copy()
        self.intercept_hidden_ = self._c.detach().cpu().numpy().copy()
        self.intercept_visible_ = self._b.detach().cpu().numpy().copy()

    def _restore(self):
        """Tensors from the public attributes (after clone/unpickle or set by hand)."""
        if getattr(self, "_W", None) is None:
            self._device = resolve_device(self.device)
            self._rng, self._gen = make_generator(self.random_state, self._device)
            self._W = torch.from_numpy(self.components_.T.copy()).to(self._device)
            self._b = torch.from_numpy(self.intercept_visible_.copy()).to(self._device)
            self._c = torch.from_numpy(self.intercept_hidden_.copy()).to(self._device)
            self._reset_training_state()

    # ------------------------------------------------------------------ public
    def fit(self, X, y=None):
        """Train on X (n_samples, n_features) for ``epochs`` epochs; returns self."""
        self._check_params()
        X = self._validate(X, reset=True)
        self._init_state(X)
        batches = Batches(X, self._device, self._input_transform())
        with torch.no_grad():
            for epoch in range(int(self.epochs)):
                errors = [self._cd_step(self._take(batches, idx), self.learning_rate)
                          for idx in batches.epoch(int(self.batch_size), self._rng)]
                error = float(torch.stack(errors).mean()) if errors else 0.0
                check_finite(error, "RBM", epoch + 1, float(self.learning_rate), "learning_rate")
                if self.verbose:
                    print(f"[RBM] epoch {epoch + 1}/{self.epochs} reconstruction error {error:.4f}")
        self._sync()
        return self

    def partial_fit(self, X, y=None):
        """One pass of CD over X (a minibatch or a block of them); returns self."""
        self._check_params()
        first = not hasattr(self, "components_")
        X = self._validate(X, reset=first)
        if first:
            self._init_state(X)
        else:
            self._restore()
        batches = Batches(X, self._device, self._input_transform())
        with torch.no_grad():
            for idx in batches.epoch(int(self.batch_size), self._rng):
                self._cd_step(self._take(batches, idx), self.learning_rate)
        self._sync()
        return self

    def _apply(self, X, fn):
        check_is_fitted(self, "components_")
        self._restore()
        X = self._validate(X, reset=False)
        with torch.no_grad():
            parts = [fn(chunk).cpu().numpy() for chunk in Batches(X, self._device, self._input_transform()).chunks()]
        return np.concatenate(parts) if parts else np.empty((0,))

    def transform(self, X):
        """Hidden unit means E[h | v], shape (n_samples, n_hidden), float32."""
        return self._apply(X, self._mean_hiddens)

    def free_energy(self, X):
        """F(v) for each sample (standardised inputs for Gaussian units), shape (n_samples,)."""
        return self._apply(X, self._free_energy).astype(np.float64)

    def score_samples(self, X):
        """-F(v): the unnormalised log-likelihood of each sample (higher is more probable)."""
        return -self.free_energy(X)

    def reconstruction_error(self, X) -> float:
        """Mean squared error of the mean-field reconstruction v -> E[h|v] -> E[v|h] (summed over
        features, averaged over samples)."""
        errs = self._apply(X, lambda v: ((v - self._mean_visibles(self._mean_hiddens(v))) ** 2).sum(dim=1))
        return float(np.mean(errs))


