"""Every category the generator draws, by name: the paper's 10 and the RGB-D Scenes' four
(:mod:`.shapes`), then further Washington categories of distinct shapes (:mod:`.household`), then
its fruit and vegetables (:mod:`.produce`)."""

from __future__ import annotations

import numpy as np

from .. import CATEGORIES, HOUSEHOLD_CATEGORIES, PRODUCE_CATEGORIES, SCENE_CATEGORIES
from .household import HOUSEHOLD_FAMILIES
from .produce import PRODUCE_FAMILIES
from .shapes import FAMILIES as _TABLE_FAMILIES
from .shapes import Shape

__all__ = ["FAMILIES", "GENERATED_CATEGORIES", "make_shape"]

FAMILIES = {**_TABLE_FAMILIES, **HOUSEHOLD_FAMILIES, **PRODUCE_FAMILIES}
# in this order (a category's index seeds its instances: appended categories leave the others' views as they were)
GENERATED_CATEGORIES = CATEGORIES + SCENE_CATEGORIES + HOUSEHOLD_CATEGORIES + PRODUCE_CATEGORIES
assert tuple(FAMILIES) == GENERATED_CATEGORIES


def make_shape(category: str, rng: np.random.Generator, colour_rng: np.random.Generator) -> Shape:
    """Draw one instance of ``category``: its shape from ``rng``, its colours from ``colour_rng``."""
    if category not in FAMILIES:
        raise ValueError(f"unknown category {category!r}; choose from {', '.join(GENERATED_CATEGORIES)}")
    return FAMILIES[category](rng, colour_rng)
