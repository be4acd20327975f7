"""The two networks a :class:`~dbn3d.learn.DBNClassifier` fine-tunes, chosen once in ``fit``:

* :class:`FeedForward`: the pre-trained (or random) layers under a softmax layer, trained by
  backprop (``fine_tune="backprop"``) or with the stack frozen (``fine_tune="none"``);
* :class:`UpDown`: the contrastive wake-sleep ("up-down") algorithm of Hinton, Osindero and Teh
  (2006, appendix B), with untied recognition and generative weights and the top RBM joined to
  the labels.

Both draw every random number from the estimator's generator, so a seeded fit repeats exactly,
and both give and take the estimator's public ``coefs_`` / ``intercepts_``.
"""

from __future__ import annotations

import numpy as np
import torch


def activate(x, activation: str):
    """The hidden units' activation, ``"sigmoid"`` or ``"relu"`` (also the DBN's pre-training pass)."""
    return torch.sigmoid(x) if activation == "sigmoid" else torch.relu(x)


def _tensor(a, device) -> torch.Tensor:
    """A float32 tensor on ``device`` from a public (numpy) array."""
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).to(device)


class FeedForward:
    """Weights and biases of ``n_in -> hidden... -> n_classes`` with ``activation`` units.

    Parameters
    ----------
    weights, biases : list of tensors
        One per layer, the softmax layer last.
    activation : {"sigmoid", "relu"}
    dropout, input_dropout : float
        Inverted-dropout rates of the hidden and input units during training.
    gen : torch.Generator
        The estimator's generator (dropout masks).
    """

    def __init__(self, weights, biases, *, activation, dropout=0.0, input_dropout=0.0, gen=None):
        self.weights, self.biases = weights, biases
        self.activation, self.dropout, self.input_dropout, self.gen = activation, dropout, input_dropout, gen

    @classmethod
    def build(cls, n_in, sizes, n_classes, pretrained, *, init_scale, device, gen, **kw) -> FeedForward:
        """From the pre-trained layers ((W, hidden bias, visible bias) each) or, when
        ``pretrained`` is None, random ones; the softmax layer is always new (small when it sits
        on a pre-trained stack, as in Hinton et al. 2006; Glorot otherwise)."""

        def random_layer(a, b, pretrained_below=False):
            if init_scale == "glorot":
                scale = 0.01 if pretrained_below else np.sqrt(2.0 / (a + b))
            else:
                scale = float(init_scale)
            return torch.randn(a, b, generator=gen, device=device) * float(scale), torch.zeros(b, device=device)

        weights, biases = [], []
        for i, n_out in enumerate(sizes):
            w, c = (pretrained[i][0], pretrained[i][1]) if pretrained is not None else random_layer(n_in, n_out)
            weights.append(w.clone().requires_grad_(True))
            biases.append(c.clone().requires_grad_(True))
            n_in = n_out
        w, c = random_layer(n_in, n_classes, pretrained_below=pretrained is not None)
        weights.append(w.requires_grad_(True))
        biases.append(c.requires_grad_(True))
        return cls(weights, biases, gen=gen, **kw)

    @classmethod
    def from_arrays(cls, coefs, intercepts, device, **kw) -> FeedForward:
        """From ``coefs_`` / ``intercepts_`` (after clone, unpickle or load)."""
        return cls([_tensor(w, device).requires_grad_(True) for w in coefs],
                   [_tensor(c, device).requires_grad_(True) for c in intercepts], **kw)

    def arrays(self) -> tuple[list, list]:
        """(coefs, intercepts) as numpy copies."""
        return ([w.detach().cpu().numpy().copy() for w in self.weights],
                [c.detach().cpu().numpy().copy() for c in self.biases])

    def tensors(self) -> list:
        return self.weights + self.biases

    def _drop(self, x, p):
        """Inverted dropout with the estimator's own generator (seeded runs repeat exactly)."""
        if p <= 0.0:
            return x
        keep = torch.empty_like(x).bernoulli_(1.0 - p, generator=self.gen)
        return x * keep * (1.0 / (1.0 - p))

    def logits(self, v, train=False):
        if train:
            v = self._drop(v, float(self.input_dropout))
        for w, c in zip(self.weights[:-1], self.biases[:-1], strict=True):
            v = activate(v @ w + c, self.activation)
            if train:
                v = self._drop(v, float(self.dropout))
        return v @ self.weights[-1] + self.biases[-1]

    def proba(self, batches) -> np.ndarray:
        with torch.no_grad():
            parts = [torch.softmax(self.logits(chunk), dim=1).cpu().numpy() for chunk in batches.chunks()]
        return np.concatenate(parts) if parts else np.empty((0, self.weights[-1].shape[1]), np.float32)

    def optimizer(self, *, learning_rate, momentum, nesterov, l2, frozen, device):
        """SGD with L2 on the weights (not the biases); ``frozen``: the softmax layer only."""
        weights = self.weights[-1:] if frozen else self.weights
        biases = self.biases[-1:] if frozen else self.biases
        if frozen:
            for t in self.weights[:-1] + self.biases[:-1]:
                t.requires_grad_(False)
        return torch.optim.SGD([{"params": weights, "weight_decay": float(l2)},
                                {"params": biases, "weight_decay": 0.0}],
                               lr=float(learning_rate), momentum=float(momentum),
                               nesterov=bool(nesterov) and momentum > 0, fused=device.type in ("cpu", "cuda"))


class UpDown:
    """Recognition weights ``rec`` (up), generative weights ``gen_w`` (down), and the top RBM
    (``w_top``, hidden bias ``c_top``, visible bias ``b_top``) over the penultimate layer's
    ``n_pen`` units joined to the softmax labels."""

    def __init__(self, rec, w_top, c_top, b_top, n_pen, gen_w=None):
        self.rec, self.w_top, self.c_top, self.b_top, self.n_pen, self.gen_w = rec, w_top, c_top, b_top, n_pen, gen_w

    @classmethod
    def from_pretrained(cls, layers, n_classes) -> UpDown:
        lower = layers[:-1]
        rec = [[w.clone(), c.clone()] for w, c, _ in lower]
        gen_w = [[w.T.clone(), b.clone()] for w, _, b in lower]  # untied copies
        w_top, c_top, b_top = (t.clone() for t in layers[-1])
        return cls(rec, w_top, c_top, b_top, w_top.shape[0] - n_classes, gen_w)

    @classmethod
    def from_arrays(cls, coefs, intercepts, label_bias, n_classes, device) -> UpDown:
        rec = [[_tensor(w, device), _tensor(c, device)] for w, c in zip(coefs[:-1], intercepts[:-1], strict=True)]
        n_pen = coefs[-1].shape[0] - n_classes
        b_top = torch.cat([torch.zeros(n_pen, device=device), _tensor(label_bias, device)])
        return cls(rec, _tensor(coefs[-1], device), _tensor(intercepts[-1], device), b_top, n_pen)

    def arrays(self) -> tuple[list, list, np.ndarray]:
        """(coefs, intercepts, label bias) as numpy copies."""
        return ([w.cpu().numpy().copy() for w, _ in self.rec] + [self.w_top.cpu().numpy().copy()],
                [c.cpu().numpy().copy() for _, c in self.rec] + [self.c_top.cpu().numpy().copy()],
                self.b_top[self.n_pen:].cpu().numpy().copy())

    def step(self, v, labels, *, lr, l2, gaussian_visible, gen):
        """One minibatch: wake pass, CD-1 at the top, sleep pass, then the generative, top and
        recognition updates (Hinton et al. 2006, appendix B). ``labels`` one-hot (n, classes)."""
        def sample(p):
            return (torch.rand(p.shape, generator=gen, device=p.device) < p).to(p.dtype)

        n = v.shape[0]
        w_top, c_top, b_top, n_pen = self.w_top, self.c_top, self.b_top, self.n_pen
        wake = [v]
        for w, c in self.rec:
            wake.append(sample(torch.sigmoid(wake[-1] @ w + c)))
        pos_in = torch.cat([wake[-1], labels], 1)
        top_pos = torch.sigmoid(pos_in @ w_top + c_top)
        top = sample(top_pos)
        x = top @ w_top.T + b_top  # CD-1 at the top
        neg_in = torch.cat([sample(torch.sigmoid(x[:, :n_pen])), torch.softmax(x[:, n_pen:], dim=1)], 1)
        top_neg = torch.sigmoid(neg_in @ w_top + c_top)
        sample(top_neg)  # the chain's next state, drawn as the algorithm does (keeps seeded runs as before)
        sleep = [neg_in[:, :n_pen]]
        for i in range(len(self.gen_w) - 1, -1, -1):
            w, b = self.gen_w[i]
            x = sleep[0] @ w + b
            if i == 0:
                sleep.insert(0, x if gaussian_visible else torch.sigmoid(x))
            else:
                sleep.insert(0, sample(torch.sigmoid(x)))
        for i, (w, b) in enumerate(self.gen_w):  # generative: predict each wake layer from above
            x = wake[i + 1] @ w + b
            pred = x if (i == 0 and gaussian_visible) else torch.sigmoid(x)
            w.add_(wake[i + 1].T @ (wake[i] - pred), alpha=lr / n)
            b.add_((wake[i] - pred).mean(0), alpha=lr)
        w_top.add_(pos_in.T @ top_pos - neg_in.T @ top_neg, alpha=lr / n)
        w_top.add_(w_top, alpha=-lr * float(l2))
        b_top.add_((pos_in - neg_in).mean(0), alpha=lr)
        c_top.add_((top_pos - top_neg).mean(0), alpha=lr)
        for i, (w, c) in enumerate(self.rec):  # recognition: predict each sleep layer from below
            pred = torch.sigmoid(sleep[i] @ w + c)
            w.add_(sleep[i].T @ (sleep[i + 1] - pred), alpha=lr / n)
            c.add_((sleep[i + 1] - pred).mean(0), alpha=lr)

    def proba(self, batches) -> np.ndarray:
        """Class posteriors from the top RBM's free energy of (penultimate units, label)."""
        out = []
        w_pen, w_lab = self.w_top[:self.n_pen], self.w_top[self.n_pen:]
        with torch.no_grad():
            for v in batches.chunks():
                for w, c in self.rec:
                    v = torch.sigmoid(v @ w + c)
                base = v @ w_pen + self.c_top
                # -F(pen, label) up to a constant: b_label + sum_j softplus(base_j + W_label,j)
                neg_free = (self.b_top[self.n_pen:]
                            + torch.nn.functional.softplus(base.unsqueeze(1) + w_lab.unsqueeze(0)).sum(2))
                out.append(torch.softmax(neg_free, dim=1).cpu().numpy())
        return np.concatenate(out) if out else np.empty((0, w_lab.shape[0]), np.float32)
