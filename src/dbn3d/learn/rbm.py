"""Restricted Boltzmann Machines trained by contrastive divergence (PyTorch backend).

Units: Bernoulli or Gaussian (unit variance) visible units; Bernoulli or noisy rectified
linear hidden units (Nair & Hinton 2010, as gdbn uses them). Training: CD-k (Hinton 2002) or
persistent CD (Tieleman 2008), minibatch SGD with momentum and L2 weight decay.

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
"""

from __future__ import annotations

import numpy as np
import torch
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from ._torch import Batches, TorchStateMixin, make_generator, resolve_device, streaming_moments

__all__ = ["RBM"]

_RELU_TERMS = 64  # copies of the tied binary unit summed in the ReLU free energy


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
    batch_size : int, default=64
    epochs : int, default=10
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

    _TRANSIENT = ("_W", "_b", "_c", "_vel", "_chain", "_gen", "_device")

    def __init__(self, n_hidden: int = 256, *, visible: str = "bernoulli", hidden: str = "bernoulli", k: int = 1,
                 persistent: bool = False, learning_rate: float = 0.01, momentum: float = 0.5, l2: float = 1e-4,
                 batch_size: int = 64, epochs: int = 10, random_state=None, device: str = "auto", verbose: int = 0):
        self.n_hidden = n_hidden
        self.visible = visible
        self.hidden = hidden
        self.k = k
        self.persistent = persistent
        self.learning_rate = learning_rate
        self.momentum = momentum
        self.l2 = l2
        self.batch_size = batch_size
        self.epochs = epochs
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

    def _validate(self, X, reset):
        return validate_data(self, X, reset=reset, dtype=[np.float32, np.float64], ensure_min_samples=1)

    # ------------------------------------------------------------- the algebra
    def _init_state(self, X):
        self._device = resolve_device(self.device)
        self._rng, self._gen = make_generator(self.random_state, self._device)
        d = X.shape[1]
        if self.visible == "gaussian":
            mean, std, _, _ = streaming_moments(X)
            self.mean_ = mean.astype(np.float32)
            self.scale_ = np.where(std > 1e-8, std, 1.0).astype(np.float32)
        else:
            self.mean_ = np.zeros(d, np.float32)
            self.scale_ = np.ones(d, np.float32)
        w = torch.randn(d, int(self.n_hidden), generator=self._gen, device=self._device) * 0.01
        self._W = w
        self._b = torch.zeros(d, device=self._device)
        self._c = torch.zeros(int(self.n_hidden), device=self._device)
        self._vel = [torch.zeros_like(t) for t in (self._W, self._b, self._c)]
        self._chain = None

    def _standardize(self, block: np.ndarray) -> np.ndarray:
        return (block - self.mean_) / self.scale_

    def _mean_hiddens(self, v: torch.Tensor) -> torch.Tensor:
        x = v @ self._W + self._c
        return torch.sigmoid(x) if self.hidden == "bernoulli" else torch.relu(x)

    def _sample_hiddens(self, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = v @ self._W + self._c
        if self.hidden == "bernoulli":
            p = torch.sigmoid(x)
            return p, (torch.rand(p.shape, generator=self._gen, device=p.device) < p).to(p.dtype)
        # noisy ReLU: max(0, x + N(0, sigmoid(x))), mean max(0, x)
        noise = torch.randn(x.shape, generator=self._gen, device=x.device) * torch.sigmoid(x).sqrt()
        return torch.relu(x), torch.relu(x + noise)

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

    def _cd_step(self, v0: torch.Tensor, lr: float):
        """One CD-k / PCD update on the minibatch v0; returns its reconstruction error."""
        h0_mean, h0 = self._sample_hiddens(v0)
        if self.persistent:
            if self._chain is None or self._chain.shape[0] != v0.shape[0]:
                self._chain = h0
            hk = self._chain
        else:
            hk = h0
        for _ in range(int(self.k)):
            vk = self._mean_visibles(hk)
            hk_mean, hk = self._sample_hiddens(vk)
        if self.persistent:
            self._chain = hk
        n = v0.shape[0]
        vel_w, vel_b, vel_c = self._vel
        # weights: vel = momentum * vel + lr/n * [v0; vk]^T [h0; -hk] - lr * l2 * W, the first two
        # terms in one GEMM (beta folds the momentum in), then W += vel
        torch.addmm(vel_w, torch.cat([v0, vk]).T, torch.cat([h0_mean, -hk_mean]), beta=self.momentum,
                    alpha=lr / n, out=vel_w)
        if self.l2:
            vel_w.add_(self._W, alpha=-lr * self.l2)
        self._W.add_(vel_w)
        vel_b.mul_(self.momentum).add_((v0 - vk).mean(dim=0), alpha=lr)
        vel_c.mul_(self.momentum).add_((h0_mean - hk_mean).mean(dim=0), alpha=lr)
        self._b.add_(vel_b)
        self._c.add_(vel_c)
        # reconstruction error of this step's own negative phase (no extra matrix product)
        return float(((v0 - vk) ** 2).sum(dim=1).mean())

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
            self._vel = [torch.zeros_like(t) for t in (self._W, self._b, self._c)]
            self._chain = None

    # ------------------------------------------------------------------ public
    def fit(self, X, y=None):
        """Train on X (n_samples, n_features) for ``epochs`` epochs; returns self."""
        self._check_params()
        X = self._validate(X, reset=True)
        self._init_state(X)
        batches = Batches(X, self._device, self._standardize)
        with torch.no_grad():
            for epoch in range(int(self.epochs)):
                errors = [self._cd_step(batches.take(idx), self.learning_rate)
                          for idx in batches.epoch(int(self.batch_size), self._rng)]
                if self.verbose:
                    print(f"[RBM] epoch {epoch + 1}/{self.epochs} reconstruction error {np.mean(errors):.4f}")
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
        batches = Batches(X, self._device, self._standardize)
        with torch.no_grad():
            for idx in batches.epoch(int(self.batch_size), self._rng):
                self._cd_step(batches.take(idx), self.learning_rate)
        self._sync()
        return self

    def _apply(self, X, fn):
        check_is_fitted(self, "components_")
        self._restore()
        X = self._validate(X, reset=False)
        with torch.no_grad():
            parts = [fn(chunk).cpu().numpy() for chunk in Batches(X, self._device, self._standardize).chunks()]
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


