"""dbn3d: 3D object recognition from RGB-D point clouds.

Segmented object cloud -> 3D SIFT keypoints -> SHOT / CSHOT descriptors -> a Deep Belief
Network -> object class, with PCL-compatible features and a scikit-learn-style classifier.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from .cloud import PointCloud
from .errors import CloudFormatError, Dbn3dError, Dbn3dWarning
from .features import CSHOT_LENGTH, SHOT_LENGTH, cshot, shot, shot_lrf
from .io import read_cloud, write_cloud
from .keypoints import sift_keypoints, uniform_keypoints, voxel_keypoints
from .learn import RBM, DBNClassifier, ModelFormatError
from .normals import estimate_normals
from .search import RadiusSearch

try:
    __version__ = version("dbn3d")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

__all__ = [
    "PointCloud", "CloudFormatError", "Dbn3dError", "Dbn3dWarning", "read_cloud", "write_cloud",
    "estimate_normals", "shot_lrf", "shot", "cshot", "SHOT_LENGTH", "CSHOT_LENGTH", "RadiusSearch",
    "sift_keypoints", "uniform_keypoints", "voxel_keypoints",
    "RBM", "DBNClassifier", "ModelFormatError",
    "__version__",
]
