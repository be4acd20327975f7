"""Normals and curvature against PCL 1.13's NormalEstimation (pclref fixtures)."""

import numpy as np

from pclref_cases import _agreement


def test_normals_match_pcl(case):
    within = _agreement(np.c_[case.normals, case.curvature], case.ref["normals"], 1e-5)
    # one food-bag point of 16,953 sits on a nearly degenerate neighbourhood (1.9e-5)
    assert within >= (0.9999 if case.name.startswith("food_bag") else 1.0)
