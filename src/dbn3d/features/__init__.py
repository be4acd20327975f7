"""Local 3D descriptors (SHOT reference frames, SHOT352, SHOT-colour CSHOT1344, FPFH33) and
whole-view descriptors (CIELab colour histogram, size and shape statistics, VFH).

``LOCAL_DESCRIPTORS`` and ``GLOBAL_DESCRIPTORS`` are the one name -> implementation tables:
``describe``, the Recognizer, the feature store, the CLI's choices and the saved models' checks
read them, so a new descriptor is its module plus one line here.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .fpfh import FPFH_LENGTH, fpfh
from .lrf import shot_lrf
from .shot import CSHOT_LENGTH, SHOT_LENGTH, cshot, shot
from .vfh import VFH_LENGTH, vfh
from .whole import (
    COLOUR_SHAPE_LENGTH,
    LAB_HISTOGRAM_LENGTH,
    SHAPE_EXTENTS,
    SHAPE_STATISTICS_LENGTH,
    SHAPE_UPRIGHT_LENGTH,
    colour_shape,
    lab_histogram,
    shape_statistics,
    shape_upright,
)

__all__ = ["shot_lrf", "shot", "cshot", "fpfh", "SHOT_LENGTH", "CSHOT_LENGTH", "FPFH_LENGTH", "lab_histogram",
           "shape_statistics", "colour_shape", "shape_upright", "vfh", "VFH_LENGTH", "GLOBAL_DESCRIPTORS", "GlobalDescriptor",
           "global_descriptor", "LOCAL_DESCRIPTORS", "LocalDescriptor", "local_descriptor"]


def _part_columns(parts) -> dict[str, slice]:
    out, start = {}, 0
    for name, length in parts:
        out[name] = slice(start, start + length)
        start += length
    return out


@dataclass(frozen=True)
class LocalDescriptor:
    """A keypoint descriptor: ``function(surface, keypoints (K, 3), radius, normals=, search=) ->
    (K, length)`` float32, a NaN row where it is undefined.

    ``parts``: registered descriptors it begins with, names and lengths in order (CSHOT's first
    352 values are SHOT's histogram, scaled with the colour part to one unit norm); a Recognizer
    may use a part alone (its ``local_part``)."""

    name: str
    function: Callable
    length: int
    needs_color: bool
    summary: str
    parts: tuple[tuple[str, int], ...] = ()

    def part_columns(self) -> dict[str, slice]:
        """Each part's columns of the descriptor, by name (empty without parts)."""
        return _part_columns(self.parts)


LOCAL_DESCRIPTORS = {
    "cshot": LocalDescriptor("cshot", cshot, CSHOT_LENGTH, True, "SHOT-colour: shape + CIELab, PCL SHOTColorEstimation",
                             parts=(("shot", SHOT_LENGTH),)),
    "shot": LocalDescriptor("shot", shot, SHOT_LENGTH, False, "SHOT: signatures of normals, PCL SHOTEstimation"),
    "fpfh": LocalDescriptor("fpfh", fpfh, FPFH_LENGTH, False, "Fast Point Feature Histograms, PCL FPFHEstimation"),
}


def local_descriptor(name: str) -> LocalDescriptor:
    """The registered keypoint descriptor ``name`` (clear error for an unknown one)."""
    try:
        return LOCAL_DESCRIPTORS[name]
    except KeyError:
        raise ValueError(f"descriptor must be one of {', '.join(LOCAL_DESCRIPTORS)}, got {name!r}") from None


@dataclass(frozen=True)
class GlobalDescriptor:
    """A whole-view descriptor: ``function(cloud, normals) -> (length,)`` float32.

    ``parts``: for a descriptor that is other registered descriptors side by side, their names
    and lengths in order (``colour-shape`` = ``colour`` then ``shape``); a Recognizer may use one
    part alone (its ``global_part``). ``needs_normals``: whether ``function`` reads ``normals``
    (when not, a view described by its whole-view descriptor alone costs no normal estimation).
    ``reads_up``: whether it reads how the view stands to +z, the camera's up in the Washington
    axes (a cloud in other axes must be turned first: :func:`dbn3d.orientation.turn_up`)."""

    name: str
    function: Callable
    length: int
    needs_color: bool
    summary: str
    parts: tuple[tuple[str, int], ...] = ()
    needs_normals: bool = False
    extents: int | None = None  # first column of the view's 2-98 % extents along its principal axes
    reads_up: bool = False  # whether function reads the cloud's +z as the camera's up (the Washington axes)

    def part_columns(self) -> dict[str, slice]:
        """Each part's columns of the descriptor, by name (empty without parts)."""
        return _part_columns(self.parts)

    def silhouette(self, G) -> np.ndarray | None:
        """The two largest of each view's 2-98 % extents along its principal axes, (n, 2) metres,
        largest first, from descriptors ``G`` (n, length) of this kind; NaN rows where a view has
        none; None for a descriptor that holds no extents."""
        if self.extents is None:
            return None
        G = np.asarray(G, dtype=np.float64).reshape(-1, self.length)
        return -np.sort(-G[:, self.extents:self.extents + 3], axis=1)[:, :2]


GLOBAL_DESCRIPTORS = {
    "colour-shape": GlobalDescriptor("colour-shape", lambda cloud, normals: colour_shape(cloud), COLOUR_SHAPE_LENGTH,
                                     True, "CIELab histogram, colour mean/spread, sizes in metres, D2",
                                     parts=(("colour", LAB_HISTOGRAM_LENGTH), ("shape", SHAPE_STATISTICS_LENGTH)),
                                     extents=LAB_HISTOGRAM_LENGTH + SHAPE_EXTENTS),
    "colour": GlobalDescriptor("colour", lambda cloud, normals: lab_histogram(cloud), LAB_HISTOGRAM_LENGTH, True,
                               "CIELab histogram and colour mean/spread"),
    "shape": GlobalDescriptor("shape", lambda cloud, normals: shape_statistics(cloud), SHAPE_STATISTICS_LENGTH,
                              False, "sizes in metres (covariance, extents) and D2", extents=SHAPE_EXTENTS),
    "shape-upright": GlobalDescriptor("shape-upright", lambda cloud, normals: shape_upright(cloud),
                                      SHAPE_UPRIGHT_LENGTH, False,
                                      "sizes in metres, D2, and how the view stands to the camera's up (z)",
                                      extents=SHAPE_EXTENTS, reads_up=True),
    "vfh": GlobalDescriptor("vfh", lambda cloud, normals: vfh(cloud, normals), VFH_LENGTH, False,
                            "Viewpoint Feature Histogram, equal to PCL's VFHEstimation", needs_normals=True),
}


def global_descriptor(name: str) -> GlobalDescriptor:
    """The registered whole-view descriptor ``name`` (clear error for an unknown one)."""
    try:
        return GLOBAL_DESCRIPTORS[name]
    except KeyError:
        raise ValueError(f"unknown global descriptor {name!r}; choose from {', '.join(GLOBAL_DESCRIPTORS)}") from None
