"""Datasets: the Washington RGB-D Object Dataset layouts (and the synthetic generator)."""
