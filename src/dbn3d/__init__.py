"""dbn3d: 3D object recognition from RGB-D point clouds.

Segmented object cloud -> 3D SIFT keypoints -> SHOT / CSHOT descriptors -> a Deep Belief
Network -> object class, with PCL-compatible features and a scikit-learn-style classifier.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from pathlib import Path as _Path

from ._lazy import lazy_attributes
from ._numba_cache import configure as _configure_numba_cache
from .errors import CloudFormatError, Dbn3dError, Dbn3dWarning

_configure_numba_cache(_Path(__file__).parent)  # before any kernel is compiled

# Everything else is imported on first use (PEP 562): `dbn3d --version`, `info` and `convert`
# need neither torch nor scikit-learn nor the numba kernels, and start in a fraction of a second.
_LAZY = {
    "PointCloud": ".cloud", "cshot": ".features", "shot": ".features", "shot_lrf": ".features",
    "SHOT_LENGTH": ".features", "CSHOT_LENGTH": ".features", "read_cloud": ".io", "write_cloud": ".io",
    "sift_keypoints": ".keypoints", "uniform_keypoints": ".keypoints", "voxel_keypoints": ".keypoints",
    "RBM": ".learn", "DBNClassifier": ".learn", "ModelFormatError": ".learn",
    "estimate_normals": ".normals", "RadiusSearch": ".search", "Recognizer": ".pipeline",
    "read_frame": ".scene", "frame_from_rgbd": ".scene", "frame_from_cloud": ".scene", "segment_scene": ".scene", "recognize_scene": ".scene",
    "SceneParams": ".scene",
    "pretrained": ".pretrained_model", "set_threads": "._parallel",
}


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())

try:
    __version__ = version("dbn3d")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

__all__ = [
    "PointCloud", "CloudFormatError", "Dbn3dError", "Dbn3dWarning", "read_cloud", "write_cloud",
    "estimate_normals", "shot_lrf", "shot", "cshot", "SHOT_LENGTH", "CSHOT_LENGTH", "RadiusSearch",
    "sift_keypoints", "uniform_keypoints", "voxel_keypoints",
    "RBM", "DBNClassifier", "ModelFormatError", "Recognizer",
    "read_frame", "frame_from_rgbd", "frame_from_cloud", "segment_scene", "recognize_scene", "SceneParams", "pretrained",
    "set_threads", "__version__",
]
