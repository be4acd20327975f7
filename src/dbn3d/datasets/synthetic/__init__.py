"""The embedded default: a synthetic Washington-style RGB-D dataset (shapes, camera, sensor)."""

from .families import GENERATED_CATEGORIES
from .generate import GENERATOR_VERSION, VIDEOS, GeneratorError, generate
from .shapes import CATEGORIES

__all__ = ["generate", "GeneratorError", "CATEGORIES", "GENERATED_CATEGORIES", "VIDEOS", "GENERATOR_VERSION"]
