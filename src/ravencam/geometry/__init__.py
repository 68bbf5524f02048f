"""Pure numpy geometry: stereo pairing, triangulation (paper eqs. 1–4), image plane (eqs. 5–6)."""

from ravencam.geometry.detections import Detection, StereoDetections, reference_points
from ravencam.geometry.pose import VERTICAL_LIMIT, CameraPose, camera_basis

__all__ = [
    "Detection",
    "StereoDetections",
    "reference_points",
    "CameraPose",
    "camera_basis",
    "VERTICAL_LIMIT",
]
