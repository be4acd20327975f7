"""Local 3D descriptors (SHOT reference frames, SHOT352, SHOT-colour CSHOT1344) and whole-view
descriptors (CIELab colour histogram, size and shape statistics).

``GLOBAL_DESCRIPTORS`` is the one name -> implementation table of the whole-view descriptors:
a new one is its module plus one line here.
"""

from collections.abc import Callable
from dataclasses import dataclass

from .lrf import shot_lrf
from .shot import CSHOT_LENGTH, SHOT_LENGTH, cshot, shot
from .vfh import VFH_LENGTH, vfh
from .whole import (
    COLOUR_SHAPE_LENGTH,
    LAB_HISTOGRAM_LENGTH,
    SHAPE_STATISTICS_LENGTH,
    colour_shape,
    lab_histogram,
    shape_statistics,
)

__all__ = ["shot_lrf", "shot", "cshot", "SHOT_LENGTH", "CSHOT_LENGTH", "lab_histogram", "shape_statistics",
           "colour_shape", "vfh", "VFH_LENGTH", "GLOBAL_DESCRIPTORS", "GlobalDescriptor", "global_descriptor"]


@dataclass(frozen=True)
class GlobalDescriptor:
    """A whole-view descriptor: ``function(cloud, normals) -> (length,)`` float32."""

    name: str
    function: Callable
    length: int
    needs_color: bool
    summary: str


GLOBAL_DESCRIPTORS = {
    "colour-shape": GlobalDescriptor("colour-shape", lambda cloud, normals: colour_shape(cloud), COLOUR_SHAPE_LENGTH,
                                     True, "CIELab histogram, colour mean/spread, sizes in metres, D2"),
    "colour": GlobalDescriptor("colour", lambda cloud, normals: lab_histogram(cloud), LAB_HISTOGRAM_LENGTH, True,
                               "CIELab histogram and colour mean/spread"),
    "shape": GlobalDescriptor("shape", lambda cloud, normals: shape_statistics(cloud), SHAPE_STATISTICS_LENGTH,
                              False, "sizes in metres (covariance, extents) and D2"),
    "vfh": GlobalDescriptor("vfh", lambda cloud, normals: vfh(cloud, normals), VFH_LENGTH, False,
                            "Viewpoint Feature Histogram, equal to PCL's VFHEstimation"),
}


def global_descriptor(name: str) -> GlobalDescriptor:
    """The registered whole-view descriptor ``name`` (clear error for an unknown one)."""
    try:
        return GLOBAL_DESCRIPTORS[name]
    except KeyError:
        raise ValueError(f"unknown global descriptor {name!r}; choose from {', '.join(GLOBAL_DESCRIPTORS)}") from None
