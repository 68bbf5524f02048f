"""The pinhole projection, once: camera-frame points to pixels, and arm-frame points to both eyes.

Camera coordinates are the rows ``(h, -v, n)`` of the pose's basis (x right, y down, z along the optical
axis; docs/design.md, Camera basis); the left eye sits at ``C - (S/2)·h``, the right at ``C + (S/2)·h``
(docs/design.md, Stereo). Pixel coordinates are continuous: pixel ``i`` spans ``[i, i + 1)``.
"""

from __future__ import annotations

import numpy as np

from ravencam.config.camera import StereoCamera
from ravencam.geometry.pose import CameraPose

__all__ = ["pinhole_px", "project_points"]


def pinhole_px(points_cam: np.ndarray, camera: StereoCamera) -> np.ndarray:
    """``(N, 3)`` mm in one eye's camera frame → ``(N, 2)`` px: ``(fx·x/z + cx, fy·y/z + cy)``."""
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[:, 2]
    return np.column_stack([camera.fx * p[:, 0] / z + camera.cx, camera.fy * p[:, 1] / z + camera.cy])


def project_points(
    points_arm: np.ndarray, pose: CameraPose, camera: StereoCamera
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels of arm-frame points in both eyes: ``(left (N, 2) px, right (N, 2) px, depth (N,) mm)``.

    ``depth`` is the distance along the optical axis (the same for both eyes of a rectified pair).
    """
    mid = pose.to_camera(np.atleast_2d(np.asarray(points_arm, dtype=np.float64)))
    half = np.array([0.5 * camera.baseline_mm, 0.0, 0.0])
    # the left eye at C - (S/2)·h sees a point S/2 further right than the midpoint does
    return pinhole_px(mid + half, camera), pinhole_px(mid - half, camera), mid[:, 2]
