"""Describing one view: the settings that decide its descriptors (:class:`FeatureParams`), the
keypoint detectors by name (:data:`KEYPOINT_DETECTORS`) and :func:`describe`, the feature half of
the :class:`~dbn3d.pipeline.Recognizer`.

Per cloud: invalid and stray points dropped -> (optional voxel grid) -> normals -> keypoints ->
descriptors (NaN rows dropped and counted), and the whole-view descriptor when asked for.

Defaults (metres) are for Kinect object views at 0.6-1.0 m: normals over 1 cm, SIFT on the
RGB luma from 3 mm (4 octaves, 3 scales, contrast 0.005, the configuration checked against PCL
on the real food-bag view), SHOT support 5 cm. ``benchmarks/sweep_defaults.py`` measures the
choice (docs/benchmarks.md, "The Recognizer's defaults").
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ._arrays import column_max, column_min
from ._validation import is_count, is_number
from .cloud import PointCloud
from .errors import Dbn3dWarning
from .features import global_descriptor as features_global
from .features import local_descriptor as features_local
from .filters import remove_nan, remove_strays, voxel_grid
from .keypoints import sift_keypoints, uniform_keypoints, voxel_keypoints
from .normals import estimate_normals
from .orientation import axes_up
from .search import RadiusSearch

__all__ = ["FeatureParams", "Description", "describe", "KEYPOINT_DETECTORS", "DEFAULT_SIFT", "DEFAULT_SUPPORT_RADIUS",
           "DEFAULT_NORMAL_RADIUS", "is_radius"]

DEFAULT_SIFT = {"min_scale": 0.003, "n_octaves": 4, "n_scales_per_octave": 3, "min_contrast": 0.005}
DEFAULT_SUPPORT_RADIUS = 0.05  # metres; benchmarks/sweep_defaults.py and docs/benchmarks.md say why
DEFAULT_NORMAL_RADIUS = 0.01  # metres
DEFAULT_LEAF = 0.01
MIN_POINTS = 30
# a cloud of more points is voxel-filtered first, from SIFT's smallest scale up (a Kinect object
# view at 0.6-1 m has 5,000-40,000; a 640x480 frame 307,200)
MAX_VIEW_POINTS = 200_000
MIN_EXTENT = 0.002  # metres: a view smaller than this along every axis is not an object
MAX_RADIUS = 1.0  # metres: a larger normal or support radius is a unit mistake for an object
MIN_RADIUS = 1e-4  # metres: a smaller one (0.1 mm, far below a depth camera's point spacing) is one too


def is_radius(value) -> bool:
    """Whether ``value`` is a normal or support radius (or voxel leaf) an object view can have:
    a number of metres in [MIN_RADIUS, MAX_RADIUS]."""
    if isinstance(value, np.floating):
        value = float(value)
    return is_number(value) and MIN_RADIUS <= value <= MAX_RADIUS


def _checked_radius(name: str, value) -> float:
    """``value`` as a float, or ValueError naming ``name`` when it is not :func:`is_radius`."""
    if not is_radius(value):
        raise ValueError(f"{name} is {value!r} m; radii are metres, between {MIN_RADIUS:g} and {MAX_RADIUS:g} "
                         "(0.01 = 1 cm)")
    return float(value)


def _sift(cloud: PointCloud, params: dict) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # too small for an octave: zero keypoints, which describe handles
        return sift_keypoints(cloud, **params)[:, :3]


class KeypointDetector(NamedTuple):
    """A keypoint detector as :func:`describe` runs it: ``detect(cloud, params) -> (K, 3)`` float32
    positions (metres), its parameters' defaults (an int default: a count >= 1; a float: a
    number > 0; one named in ``lengths``: metres, :func:`is_radius`), and a summary for help texts."""

    name: str
    detect: Callable[[PointCloud, dict], np.ndarray]
    defaults: dict
    summary: str
    lengths: tuple = ()

    def check(self, value) -> dict:
        """``value`` (a dict or None) with this detector's defaults filled in; ValueError naming an
        unknown parameter or a value of the wrong kind."""
        given = dict(value or {})
        unknown = sorted(set(given) - set(self.defaults))
        if unknown:
            raise ValueError(f"keypoint_params: {', '.join(unknown)} {'is' if len(unknown) == 1 else 'are'} not "
                             f"{self.name} parameters ({', '.join(self.defaults)})")
        for key, v in given.items():
            if not self.accepts(key, v):
                kind = ("a count >= 1" if isinstance(self.defaults[key], int) else
                        f"a length in [{MIN_RADIUS:g}, {MAX_RADIUS:g}] m" if key in self.lengths else "a number > 0")
                raise ValueError(f"keypoint_params: {key} must be {kind}, got {v!r}")
        return {**self.defaults, **given}

    def accepts(self, key: str, value) -> bool:
        """Whether ``value`` is a valid ``key`` parameter of this detector."""
        if key not in self.defaults:
            return False
        if isinstance(self.defaults[key], int):
            return is_count(value)
        if key in self.lengths:
            return is_radius(value)
        return is_number(value) and value > 0


# every keypoint detector by name: describe, FeatureParams, a saved model's checks and the command line read it
KEYPOINT_DETECTORS = {
    "sift": KeypointDetector("sift", _sift, DEFAULT_SIFT, "3D SIFT on the RGB luma (PCL's SIFTKeypoint)", ("min_scale",)),
    "uniform": KeypointDetector("uniform", lambda cloud, p: uniform_keypoints(cloud, float(p["leaf"])),
                                {"leaf": DEFAULT_LEAF}, "the point nearest each voxel's centre (PCL's UniformSampling)",
                                ("leaf",)),
    "voxel": KeypointDetector("voxel", lambda cloud, p: voxel_keypoints(cloud, float(p["leaf"])),
                              {"leaf": DEFAULT_LEAF}, "each voxel's centroid (PCL's VoxelGrid)", ("leaf",)),
}


def keypoint_detector(name: str) -> KeypointDetector:
    """The registered detector ``name``; ValueError naming the known ones."""
    if name not in KEYPOINT_DETECTORS:
        raise ValueError(f"keypoints must be {', '.join(repr(k) for k in KEYPOINT_DETECTORS)}, got {name!r}")
    return KEYPOINT_DETECTORS[name]


# settings renamed since files were first written: old name -> new name. Stores' meta.json and
# saved recognizers with an old name still load (FeatureParams.from_dict, Recognizer.load).
RENAMED_PARAMS = {"preprocess": "voxel_leaf"}


def renamed_params(params: dict) -> dict:
    """``params`` with every old name of :data:`RENAMED_PARAMS` replaced by its new one."""
    return {RENAMED_PARAMS.get(k, k): v for k, v in params.items()}


@dataclass(frozen=True)
class FeatureParams:
    """The settings that decide a view's descriptors: one owner, read by :func:`describe`, the
    feature store (its ``meta.json`` records :meth:`as_dict`), :meth:`Recognizer.from_store`,
    :meth:`Recognizer.feature_params` and the command line.

    ``keypoint_params`` is completed with the keypoint detector's defaults, so that a store made
    from Python with the defaults and one made by ``dbn3d extract`` record the same settings;
    ``aggregate`` is ``"global"`` (one descriptor of the whole view at its centroid) or
    ``"mean_log_proba"`` (keypoints; how their posteriors are combined is the Recognizer's
    ``aggregate``, not a feature setting).
    """

    descriptor: str = "cshot"
    keypoints: str = "sift"
    support_radius: float = DEFAULT_SUPPORT_RADIUS
    normal_radius: float = DEFAULT_NORMAL_RADIUS
    keypoint_params: dict | None = None
    aggregate: str = "mean_log_proba"
    voxel_leaf: float | None = None
    global_descriptor: str | None = "colour-shape"

    def __post_init__(self):
        from .features import GLOBAL_DESCRIPTORS

        features_local(self.descriptor)  # a clear error for an unknown name
        detector = keypoint_detector(self.keypoints)
        for name in ("support_radius", "normal_radius"):
            object.__setattr__(self, name, _checked_radius(name, getattr(self, name)))
        object.__setattr__(self, "keypoint_params", detector.check(self.keypoint_params))
        object.__setattr__(self, "aggregate", "global" if self.aggregate == "global" else "mean_log_proba")
        if self.global_descriptor is not None and self.global_descriptor not in GLOBAL_DESCRIPTORS:
            raise ValueError(f"unknown global descriptor {self.global_descriptor!r}; choose from "
                             f"{', '.join(GLOBAL_DESCRIPTORS)}")

    def as_dict(self) -> dict:
        """The JSON form (``meta.json``'s ``features``), also :func:`describe`'s keyword arguments."""
        return {"descriptor": self.descriptor, "keypoints": self.keypoints, "support_radius": self.support_radius,
                "normal_radius": self.normal_radius, "keypoint_params": dict(self.keypoint_params),
                "aggregate": self.aggregate, "voxel_leaf": self.voxel_leaf,
                "global_descriptor": self.global_descriptor}

    @classmethod
    def from_dict(cls, data: dict) -> FeatureParams:
        """Read :meth:`as_dict`'s form (also a store written before the defaults were filled in,
        or before a setting was renamed: :data:`RENAMED_PARAMS`)."""
        data = renamed_params(data)
        return cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data})

    def describe(self, cloud: PointCloud, *, local: bool = True) -> Description:
        """:func:`describe` with these settings."""
        return describe(cloud, **self.as_dict(), local=local)


@dataclass
class Description:
    """The descriptors of one view and what it took to compute them."""

    descriptors: np.ndarray  # (n_valid, D) float32
    n_points: int = 0
    n_keypoints: int = 0  # detected, before NaN rows were dropped
    n_nan: int = 0
    seconds: dict = field(default_factory=dict)
    global_descriptor: np.ndarray | None = None  # (G,) float32 when asked for; NaN if the view is too small
    reason: str | None = None  # why it has no descriptor (too few points, no keypoint, ...); None if it has
    reused: bool = False  # its local descriptors are an earlier view's of the same object (cascade_proba's known)
    silhouette: np.ndarray | None = None  # (2,) metres, without its shadow points, when its model tests proportions


def view_silhouettes(descriptions) -> np.ndarray | None:
    """(n, 2) the :attr:`Description.silhouette` of each description (NaN rows where one has none);
    None when none has one."""
    if not any(d.silhouette is not None for d in descriptions):
        return None
    return np.array([np.full(2, np.nan) if d.silhouette is None else d.silhouette for d in descriptions], np.float64)


def describe(cloud: PointCloud, *, keypoints: str = "sift", descriptor: str = "cshot",
             support_radius: float = DEFAULT_SUPPORT_RADIUS, normal_radius: float = DEFAULT_NORMAL_RADIUS,
             keypoint_params: dict | None = None, aggregate: str = "mean_log_proba", voxel_leaf: float | None = None, global_descriptor: str | None = None, local: bool = True) -> Description:
    """Keypoints and descriptors of one cloud (the feature half of :class:`Recognizer`).

    ``voxel_leaf`` is an optional voxel-grid leaf (metres) applied first; ``global_descriptor``
    (a name of :data:`dbn3d.features.GLOBAL_DESCRIPTORS`) adds the view's whole-view descriptor;
    ``local=False`` skips keypoints and local descriptors (a ``fusion="global"`` model needs none).
    """
    spec = features_local(descriptor)
    detector = None if aggregate == "global" else keypoint_detector(keypoints)
    length = spec.length
    whole = features_global(global_descriptor) if global_descriptor else None
    normal_radius = _checked_radius("normal_radius", normal_radius)
    support_radius = _checked_radius("support_radius", support_radius)
    seconds = {}
    t0 = time.perf_counter()
    cloud = remove_nan(cloud)
    cloud, strays = remove_strays(cloud, check_scale="cloud")  # check_object_scale, on the same spread
    if strays:
        warnings.warn(f"{strays} stray point{'s' if strays > 1 else ''} far from the object ignored "
                      "(over 1 m and 10x the object's size from its median point)", Dbn3dWarning, stacklevel=2)
    if voxel_leaf:
        cloud = voxel_grid(cloud, float(voxel_leaf))
    if len(cloud) > MAX_VIEW_POINTS:  # a scan, not a view: its cost would grow with every point
        before, leaf = len(cloud), float((keypoint_params or {}).get("min_scale", DEFAULT_SIFT["min_scale"]))
        cloud = voxel_grid(cloud, leaf)
        while len(cloud) > MAX_VIEW_POINTS:
            leaf *= 2.0
            cloud = voxel_grid(cloud, leaf)
        warnings.warn(f"{before} points, more than a view needs ({MAX_VIEW_POINTS}): voxel-filtered at a "
                      f"{leaf * 1000:g} mm leaf to {len(cloud)} points", Dbn3dWarning, stacklevel=2)
    n_points = len(cloud)
    # too few points, or no extent (every point on one spot, a glitch): no shape to describe, whatever
    # the colour; no descriptor, so the view is "unknown" (the reason says why) instead of some label
    flat = n_points >= MIN_POINTS and float((column_max(cloud.xyz) - column_min(cloud.xyz)).max()) < MIN_EXTENT
    if n_points < MIN_POINTS or flat:
        empty = None if whole is None else np.full(whole.length, np.nan, np.float32)
        reason = (f"its {n_points} points lie within {MIN_EXTENT * 1000:g} mm of each other: no shape to describe"
                  if flat else f"{n_points} valid point{'s' if n_points != 1 else ''}, fewer than the {MIN_POINTS} "
                  "a view needs")
        return Description(np.empty((0, length), np.float32), n_points, 0, 0, {"total": time.perf_counter() - t0},
                           empty, reason)
    if spec.needs_color and not cloud.has_color:
        raise ValueError(f"descriptor {descriptor!r} needs colour; this cloud has none (a model of SHOT reads clouds "
                         "without colour: Recognizer(descriptor='shot'), dbn3d extract --descriptor shot)")
    if whole is not None and whole.needs_color and not cloud.has_color:
        raise ValueError(f"global descriptor {whole.name!r} needs colour; this cloud has none (global_descriptor="
                         "'shape', dbn3d extract --global-descriptor shape)")
    if whole is not None and whole.reads_up:
        _warn_unless_upright(cloud, whole.name)
    if not local and (whole is None or not whole.needs_normals):
        return _whole_view_only(cloud, whole, length, seconds, t0)
    # one grid for normals and descriptors: cells of the smaller radius, rings reach the larger (cells of
    # at least 1/8 of it: exact either way, and a far smaller normal radius does not make rings of many cells)
    search = RadiusSearch(cloud.xyz, max(min(normal_radius, support_radius), max(normal_radius, support_radius) / 8))
    t = time.perf_counter()
    normals = cloud.normals
    if normals is not None and not np.isfinite(normals).all():  # NaN normals would describe nothing, silently
        bad = int((~np.isfinite(normals).all(axis=1)).sum())
        warnings.warn(f"{bad} of the file's {len(normals)} normals are not finite: normals estimated instead",
                      Dbn3dWarning, stacklevel=2)
        normals = None
    if normals is None:
        normals = estimate_normals(cloud, normal_radius, search=search)[0]
    seconds["normals"] = time.perf_counter() - t
    if not local:
        return _whole_view_only(cloud, whole, length, seconds, t0, normals)
    t = time.perf_counter()
    radius = support_radius
    if aggregate == "global":
        centre = cloud.xyz.mean(axis=0, dtype=np.float64)
        kps = centre[None].astype(np.float32)
        radius = float(np.linalg.norm(cloud.xyz - centre, axis=1).max()) * 1.01 + 1e-6
        search = RadiusSearch(cloud.xyz, radius)
    else:
        kps = detector.detect(cloud, detector.check(keypoint_params))
    seconds["keypoints"] = time.perf_counter() - t
    t = time.perf_counter()
    desc = spec.function(cloud, kps, radius, normals=normals, search=search)
    seconds["descriptors"] = time.perf_counter() - t
    ok = ~np.isnan(desc).any(axis=1)
    g = None
    if whole is not None:
        t = time.perf_counter()
        g = np.asarray(whole.function(cloud, normals), dtype=np.float32)
        seconds["global"] = time.perf_counter() - t
    seconds["total"] = time.perf_counter() - t0
    reason = None
    if not ok.any():
        reason = (f"none of its {len(kps)} keypoints has a descriptor (too few neighbours within the support radius)"
                  if len(kps) else f"no keypoint found among its {n_points} points")
    return Description(np.ascontiguousarray(desc[ok]), n_points, len(kps), int((~ok).sum()), seconds, g, reason)


def _warn_unless_upright(cloud, name) -> None:
    """Warn when where a view's points lie shows other axes than the Washington ones (z up), whose
    up a whole-view descriptor that reads it (``name``) takes for the camera's."""
    up = axes_up(cloud)
    if up is not None and up[2] < 0.5:
        shown = ", ".join(f"{v:g}" for v in up + 0.0)
        warnings.warn(f"this view lies ahead along its {'+z' if up[1] < 0 else '-z'} axis, a camera's "
                      f"{'optical' if up[1] < 0 else 'OpenGL'} axes (up {shown}): the whole-view descriptor {name!r} "
                      f"reads +z as the camera's up; turn the view first, dbn3d.orientation.turn_up(cloud, ({shown})) "
                      "(dbn3d predict and dbn3d scene turn it themselves)", Dbn3dWarning, stacklevel=3)


def _whole_view_only(cloud, whole, length, seconds, t0, normals=None) -> Description:
    """The Description of ``describe(..., local=False)``: no keypoints, the whole-view descriptor
    (from ``normals`` when it reads them)."""
    t = time.perf_counter()
    g = np.asarray(whole.function(cloud, normals), dtype=np.float32) if whole is not None else None
    seconds["global"] = time.perf_counter() - t
    seconds["total"] = time.perf_counter() - t0
    reason = None if g is None or np.isfinite(g).all() else "its whole-view descriptor could not be computed"
    return Description(np.empty((0, length), np.float32), len(cloud), 0, 0, seconds, g, reason)
