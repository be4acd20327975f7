"""Expected calibration error and the reliability diagram, against scikit-learn's
calibration_curve (the same equal-width bins) and a case worked by hand."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.calibration import calibration_curve

from dbn3d.calibration import expected_calibration_error, reliability_bins, reliability_png


def test_bins_are_scikit_learn_s_calibration_curve():
    rng = np.random.default_rng(0)
    conf = rng.uniform(0.05, 0.999, 2000)
    correct = rng.uniform(size=2000) < conf ** 2  # overconfident
    true, pred = calibration_curve(correct, conf, n_bins=10, strategy="uniform")
    bins = [b for b in reliability_bins(conf, correct, 10) if b["n"]]
    np.testing.assert_allclose([b["accuracy"] for b in bins], true)
    np.testing.assert_allclose([b["confidence"] for b in bins], pred)
    n = np.array([b["n"] for b in bins])
    assert expected_calibration_error(conf, correct) == pytest.approx(np.sum(n * np.abs(true - pred)) / n.sum())
    assert expected_calibration_error(conf, correct) > 0.1


def test_ece_by_hand_and_its_bounds():
    # two bins: 0.9 confidence, 3 of 4 right (gap 0.15); 0.3 confidence, 1 of 1 right (gap 0.7)
    conf = [0.9, 0.9, 0.9, 0.9, 0.3]
    ok = [True, True, True, False, True]
    assert expected_calibration_error(conf, ok) == pytest.approx((4 * 0.15 + 1 * 0.7) / 5)
    assert expected_calibration_error([1.0, 1.0], [True, True]) == 0.0
    assert np.isnan(expected_calibration_error([], []))
    for bad in ([1.5], [np.nan], [-0.1]):
        with pytest.raises(ValueError, match=r"in \[0, 1\]"):
            expected_calibration_error(bad, [True])
    with pytest.raises(ValueError, match="1 values, correct 2"):
        expected_calibration_error([0.5], [True, False])


def test_the_diagram_is_a_png():
    png = reliability_png({"a": ([0.9, 0.6, 0.8], [True, False, True])})
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 2000
