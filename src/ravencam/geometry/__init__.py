"""Pure numpy geometry: stereo pairing, triangulation (paper eqs. 1–4), image plane (eqs. 5–6)."""

from ravencam.geometry.detections import Detection, StereoDetections, reference_points
from ravencam.geometry.pairing import UNMATCHED_REASONS, Pair, PairingResult, Unmatched, pair_stereo
from ravencam.geometry.plane import (
    ImagePlane,
    image_plane,
    image_plane_batch,
    visible_half_height,
    weighted_centroid,
)
from ravencam.geometry.pose import VERTICAL_LIMIT, CameraPose, camera_basis, stack_bases
from ravencam.geometry.triangulation import MIN_DISPARITY_PX, Triangulation, triangulate, triangulate_batch

__all__ = [
    "Detection",
    "StereoDetections",
    "reference_points",
    "CameraPose",
    "camera_basis",
    "stack_bases",
    "VERTICAL_LIMIT",
    "Pair",
    "Unmatched",
    "PairingResult",
    "pair_stereo",
    "UNMATCHED_REASONS",
    "Triangulation",
    "triangulate",
    "triangulate_batch",
    "MIN_DISPARITY_PX",
    "ImagePlane",
    "image_plane",
    "image_plane_batch",
    "weighted_centroid",
    "visible_half_height",
]
