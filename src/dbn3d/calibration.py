"""Does the printed confidence mean what it says? Expected calibration error and the
reliability diagram (Guo, Pleiss, Sun and Weinberger, "On calibration of modern neural
networks", ICML 2017, section 2; Naeini, Cooper and Hauskrecht, AAAI 2015).

The confidence of a prediction is its highest posterior; a model is calibrated when, of the
views it names with confidence about c, a fraction about c is right. The views are put in
``n_bins`` equal-width bins of confidence over (0, 1]; the expected calibration error is the
mean over views of ``|accuracy(bin) - mean confidence(bin)|``, each bin weighted by its share of
the views.
"""

from __future__ import annotations

import numpy as np

__all__ = ["reliability_bins", "expected_calibration_error", "reliability_png"]


def reliability_bins(confidence, correct, n_bins: int = 10) -> list[dict]:
    """Per equal-width confidence bin: its edges, view count, mean confidence and accuracy.

    Parameters
    ----------
    confidence : array of shape (n,)
        Highest posterior of each prediction, in [0, 1].
    correct : array of shape (n,), bool
        Whether each prediction is right.
    n_bins : int
        Bins over (0, 1]; a confidence of exactly 0 falls in the first.

    Returns
    -------
    list of dicts with ``lo``, ``hi``, ``n``, ``confidence`` and ``accuracy`` (NaN for an empty bin).
    """
    conf = np.asarray(confidence, dtype=np.float64).ravel()
    ok = np.asarray(correct, dtype=bool).ravel()
    if conf.shape != ok.shape:
        raise ValueError(f"confidence has {conf.size} values, correct {ok.size}")
    if conf.size and (not np.isfinite(conf).all() or conf.min() < 0 or conf.max() > 1):
        raise ValueError("confidence must be finite values in [0, 1]")
    if int(n_bins) < 1:
        raise ValueError(f"n_bins must be at least 1, got {n_bins}")
    edges = np.linspace(0.0, 1.0, int(n_bins) + 1)
    which = np.clip(np.searchsorted(edges, conf, side="left") - 1, 0, int(n_bins) - 1)
    out = []
    for b in range(int(n_bins)):
        m = which == b
        out.append({"lo": float(edges[b]), "hi": float(edges[b + 1]), "n": int(m.sum()),
                    "confidence": float(conf[m].mean()) if m.any() else float("nan"),
                    "accuracy": float(ok[m].mean()) if m.any() else float("nan")})
    return out


def expected_calibration_error(confidence, correct, n_bins: int = 10) -> float:
    """ECE in [0, 1]: the view-weighted mean gap between accuracy and confidence over the bins
    of :func:`reliability_bins`; NaN without views."""
    bins = reliability_bins(confidence, correct, n_bins)
    total = sum(b["n"] for b in bins)
    if not total:
        return float("nan")
    return float(sum(b["n"] * abs(b["accuracy"] - b["confidence"]) for b in bins if b["n"]) / total)


def reliability_png(sets: dict, *, n_bins: int = 10, title: str = "Reliability") -> bytes:
    """A reliability diagram: accuracy against confidence per bin for each named set of
    predictions (``{name: (confidence, correct)}``), beside the diagonal of perfect calibration;
    each legend entry gives its ECE and view count."""
    from .render import figure_png, pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="calibrated")
    for name, (conf, ok) in sets.items():
        bins = [b for b in reliability_bins(conf, ok, n_bins) if b["n"]]
        ece = expected_calibration_error(conf, ok, n_bins)
        ax.plot([b["confidence"] for b in bins], [b["accuracy"] for b in bins], marker="o", ms=4,
                label=f"{name}: ECE {ece:.3f} ({len(np.ravel(conf))} views)")
    ax.set(xlim=(0, 1), ylim=(0, 1.02), xlabel="confidence (highest posterior)", ylabel="accuracy", title=title)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return figure_png(fig, dpi=110)
