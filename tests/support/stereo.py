"""An independent pinhole stereo projector (docs/design.md's model) to check triangulation against."""

from __future__ import annotations

import numpy as np

from ravencam.config import StereoCamera
from ravencam.geometry import CameraPose


def project(points_arm: np.ndarray, pose: CameraPose, camera: StereoCamera) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(N, 2)`` of arm-frame points in the left and right eye (eyes at C ∓ (S/2)·h)."""
    h, v, n = pose.basis
    rel = np.asarray(points_arm, dtype=np.float64) - pose.position_mm
    x, y_up, z = rel @ h, rel @ v, rel @ n
    half = camera.baseline_mm / 2
    row = camera.cy - camera.fy * y_up / z
    left = np.stack([camera.cx + camera.fx * (x + half) / z, row], axis=-1)
    right = np.stack([camera.cx + camera.fx * (x - half) / z, row], axis=-1)
    return left, right
