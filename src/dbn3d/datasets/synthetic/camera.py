"""The acquisition rig of the Washington dataset: a fixed Kinect v1 and a turntable.

The object stands on a turntable (rotation about the vertical z axis); the camera looks at
the turntable's centre from ``distance`` metres at an elevation of about 30, 45 or 60 degrees
(Washington video ids 1, 2 and 4; video 2 is 45 degrees). Intrinsics: 640x480, f = 570.3 px,
centre (320, 240), the values of the dataset's own PCD conversion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...io.rgbd import KINECT_CENTER, KINECT_FOCAL

WIDTH, HEIGHT = 640, 480
ELEVATION_DEG = {1: 30.0, 2: 45.0, 4: 60.0}


@dataclass
class Camera:
    """A pinhole camera: centre (3,), rotation rows (right, down, forward), intrinsics."""

    centre: np.ndarray
    rotation: np.ndarray
    focal: float = KINECT_FOCAL
    cx: float = KINECT_CENTER[0]
    cy: float = KINECT_CENTER[1]

    @classmethod
    def looking_at(cls, centre, target, up=(0.0, 0.0, 1.0)) -> Camera:
        centre = np.asarray(centre, float)
        forward = np.asarray(target, float) - centre
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return cls(centre, np.stack([right, down, forward]))

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (n, 2) of world points."""
        cam = (points - self.centre) @ self.rotation.T
        return np.c_[self.cx + self.focal * cam[:, 0] / cam[:, 2], self.cy + self.focal * cam[:, 1] / cam[:, 2]]

    def rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Unit world directions (n, 3) through pixel centres (u, v)."""
        d = np.c_[(u - self.cx) / self.focal, (v - self.cy) / self.focal, np.ones(len(u))]
        d = d @ self.rotation
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Depth along the optical axis (metres), as a depth camera measures it."""
        return (points - self.centre) @ self.rotation[2]


def turntable_camera(video: int, rng: np.random.Generator, distance: float, target_height: float,
                     elevation_deg: float | None = None) -> Camera:
    """The camera of one video, with a small random jitter of elevation, distance and aim.

    ``elevation_deg``: the camera's elevation above the turntable's plane (degrees); None, the
    Washington video's (:data:`ELEVATION_DEG`)."""
    base = ELEVATION_DEG[video] if elevation_deg is None else float(elevation_deg)
    elevation = np.deg2rad(base + rng.normal(0, 1.0))
    d = distance + rng.normal(0, 0.01)
    centre = np.array([0.0, -d * np.cos(elevation), target_height + d * np.sin(elevation)])
    target = np.array([rng.normal(0, 0.005), rng.normal(0, 0.005), target_height])
    return Camera.looking_at(centre, target)
