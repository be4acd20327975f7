"""Probabilities for classifiers that only have a decision function (the SVM baselines)."""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

__all__ = ["ProbaFromDecision", "rbf_svc_decision_function", "fit_temperature", "apply_temperature"]


class ProbaFromDecision(ClassifierMixin, BaseEstimator):
    """Gives a classifier without ``predict_proba`` one: the softmax of its decision function
    (a scikit-learn meta-estimator: cloneable, and saved by skops as any estimator)."""

    def __init__(self, estimator=None):
        self.estimator = estimator

    def fit(self, X, y):
        self.estimator.fit(X, y)
        self.classes_ = self.estimator.classes_
        return self

    def predict(self, X):
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]

    def predict_proba(self, X):
        scores = self._decision(X)
        if scores.ndim == 1:
            scores = np.c_[-scores, scores]
        scores -= scores.max(axis=1, keepdims=True)
        e = np.exp(scores)
        return e / e.sum(axis=1, keepdims=True)

    def _decision(self, X):
        from sklearn.svm import SVC

        est = self.estimator
        if isinstance(est, SVC) and est.kernel == "rbf" and len(est.classes_) > 2 \
                and est.decision_function_shape == "ovr":
            return rbf_svc_decision_function(est, X)
        return np.asarray(est.decision_function(X), dtype=np.float64)


def rbf_svc_decision_function(svc, X, chunk: int = 1024) -> np.ndarray:
    """``SVC(kernel="rbf").decision_function(X)`` (one-vs-one votes turned one-vs-rest, as
    scikit-learn does) with the kernel computed by matrix products.

    libsvm evaluates the kernel one support vector at a time; classifying every keypoint of
    every test view made the RBF-SVM baseline the demo's slowest model. Same numbers to float64
    rounding: libsvm's decision for the class pair (i, j) is sum over the support vectors of
    class i of dual_coef_[j - 1] K + sum over those of class j of dual_coef_[i] K + intercept_,
    pairs in the order (0, 1), (0, 2), ..., (1, 2), ... (``tests/test_evaluate.py`` compares).
    """
    from sklearn.utils.multiclass import _ovr_decision_function

    sv = np.asarray(svc.support_vectors_, dtype=np.float64)
    coef = np.asarray(svc.dual_coef_, dtype=np.float64)
    starts = np.concatenate([[0], np.cumsum(svc.n_support_)])
    n_classes = len(svc.classes_)
    gamma = float(svc._gamma)
    sv_sq = (sv * sv).sum(axis=1)
    out = []
    for start in range(0, len(X), chunk):
        x = np.asarray(X[start:start + chunk], dtype=np.float64)
        d2 = (x * x).sum(axis=1)[:, None] + sv_sq[None, :] - 2.0 * (x @ sv.T)
        K = np.exp(-gamma * np.maximum(d2, 0.0))
        dec = np.empty((len(x), n_classes * (n_classes - 1) // 2))
        p = 0
        for i in range(n_classes):
            si = slice(starts[i], starts[i + 1])
            for j in range(i + 1, n_classes):
                sj = slice(starts[j], starts[j + 1])
                dec[:, p] = K[:, si] @ coef[j - 1, si] + K[:, sj] @ coef[i, sj] + svc.intercept_[p]
                p += 1
        out.append(_ovr_decision_function(dec < 0, -dec, n_classes))
    return np.concatenate(out) if out else np.empty((0, n_classes))


def apply_temperature(proba: np.ndarray, temperature: float) -> np.ndarray:
    """Posteriors ``proba`` (n, K) with their log divided by ``temperature`` and renormalised
    (temperature scaling; Guo, Pleiss, Sun and Weinberger, ICML 2017): the argmax of every row
    stays, T < 1 sharpens, T > 1 softens. NaN rows stay NaN."""
    proba = np.asarray(proba, dtype=np.float64)
    if temperature == 1.0 or proba.size == 0:
        return proba
    logp = np.log(np.clip(proba, 1e-300, 1.0)) / float(temperature)
    logp -= np.max(logp, axis=1, keepdims=True)
    e = np.exp(logp)
    return e / e.sum(axis=1, keepdims=True)


def fit_temperature(proba: np.ndarray, truth: np.ndarray, bounds=(0.05, 20.0)) -> float:
    """The temperature that maximises the likelihood of the true classes ``truth`` (n,) (column
    indices) under :func:`apply_temperature` of held-out posteriors ``proba`` (n, K); 1.0 when
    there is nothing to fit on. A bounded one-dimensional search over log T."""
    from scipy.optimize import minimize_scalar

    proba, truth = np.asarray(proba, dtype=np.float64), np.asarray(truth, dtype=np.int64)
    if len(proba) < 2:
        return 1.0
    rows = np.arange(len(truth))

    def nll(log_t):
        return -float(np.mean(np.log(np.clip(apply_temperature(proba, np.exp(log_t))[rows, truth], 1e-300, 1.0))))

    res = minimize_scalar(nll, bounds=np.log(bounds), method="bounded", options={"xatol": 1e-4})
    return float(np.exp(res.x)) if res.success and nll(res.x) < nll(0.0) else 1.0
