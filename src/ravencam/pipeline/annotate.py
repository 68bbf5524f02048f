"""Annotated frames: detections and the paper's image-plane figure drawn over the left eye."""

from __future__ import annotations

import cv2
import numpy as np

from ravencam.config.settings import Settings
from ravencam.pipeline.frame import FrameAnalysis

__all__ = ["annotate_left", "CLASS_COLOURS_BGR"]

CLASS_COLOURS_BGR = {
    "left_grasper": (255, 160, 0),
    "right_grasper": (0, 200, 255),
    "red_block": (40, 40, 230),
    "green_block": (60, 200, 60),
}


def annotate_left(left_rgb: np.ndarray, analysis: FrameAnalysis | None, settings: Settings, caption: str = "") -> np.ndarray:
    """``(H, W, 3)`` BGR: the left image with boxes, reference points and, when there are objects,
    the view centre (black), centroid (red), pan/tilt tolerance (grey), desired zoom ring (pink) and the
    mean-radius circle around the centroid (red), all at the image plane's depth."""
    img = cv2.cvtColor(np.ascontiguousarray(left_rgb), cv2.COLOR_RGB2BGR)
    cam, rules = settings.camera, settings.control
    scale = img.shape[1] / cam.width
    if analysis is not None:
        for det in analysis.detections.left:
            colour = CLASS_COLOURS_BGR.get(det.label, (255, 255, 255))
            x1, y1, x2, y2 = (int(round(c * scale)) for c in det.box)
            cv2.rectangle(img, (x1, y1), (x2, y2), colour, 2, cv2.LINE_AA)
            if det.point is not None:
                cv2.circle(img, (int(det.point[0] * scale), int(det.point[1] * scale)), 4, colour, -1, cv2.LINE_AA)
        plane, prop = analysis.plane, analysis.proposal
        if plane is not None and prop.h_visible_mm:
            centre = (int(cam.cx * scale), int(cam.cy * scale))
            px_per_mm = cam.fy / plane.d_cam_mm * scale
            u, v = plane.centroid_uv_mm
            cen = (int(centre[0] + u * px_per_mm), int(centre[1] - v * px_per_mm))
            tol = int(prop.tolerance_mm * px_per_mm)
            if rules.tolerance_shape == "disk":
                cv2.circle(img, centre, tol, (200, 200, 200), 2, cv2.LINE_AA)
            else:
                cv2.rectangle(img, (centre[0] - tol, centre[1] - tol), (centre[0] + tol, centre[1] + tol), (200, 200, 200), 2)
            for r in (prop.ring_mm - prop.band_mm, prop.ring_mm + prop.band_mm):
                cv2.circle(img, centre, max(1, int(r * px_per_mm)), (203, 102, 255), 2, cv2.LINE_AA)
            cv2.circle(img, cen, max(1, int(prop.mean_radius_mm * px_per_mm)), (40, 40, 230), 2, cv2.LINE_AA)
            cv2.circle(img, centre, 6, (0, 0, 0), -1, cv2.LINE_AA)
            cv2.circle(img, cen, 6, (40, 40, 230), -1, cv2.LINE_AA)
    if caption:
        for k, line in enumerate(caption.splitlines()):
            org = (10, 28 + 24 * k)
            cv2.putText(img, line, org, cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 4, cv2.LINE_AA)
            cv2.putText(img, line, org, cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return img
