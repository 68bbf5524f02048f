"""Annotated frames: detections and the paper's image-plane figure drawn over the left eye."""

from __future__ import annotations

import cv2
import numpy as np

from ravencam.config.settings import Settings
from ravencam.pipeline.frame import FrameAnalysis
from ravencam.scene.preview import CLASS_COLOURS

__all__ = ["annotate_left", "annotate_pair", "CLASS_COLOURS_BGR"]

# the scene previews' colours, so a class looks the same in every picture ravencam draws
CLASS_COLOURS_BGR = {label: rgb[::-1] for label, rgb in CLASS_COLOURS.items()}


def annotate_left(
    left_rgb: np.ndarray, analysis: FrameAnalysis | None, settings: Settings, caption: str = ""
) -> np.ndarray:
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
                cv2.circle(
                    img, (int(det.point[0] * scale), int(det.point[1] * scale)), 4, colour, -1, cv2.LINE_AA
                )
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
                cv2.rectangle(
                    img,
                    (centre[0] - tol, centre[1] - tol),
                    (centre[0] + tol, centre[1] + tol),
                    (200, 200, 200),
                    2,
                )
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


def _overlay_mask(img: np.ndarray, rle: dict, colour, scale: float) -> None:
    from ravencam.scene.rle import decode_rle  # numpy only

    mask = decode_rle(rle)
    if scale != 1.0:
        mask = (
            cv2.resize(mask.astype(np.uint8), (img.shape[1], img.shape[0]), interpolation=cv2.INTER_NEAREST)
            > 0
        )
    img[mask] = (0.55 * img[mask] + 0.45 * np.array(colour)).astype(np.uint8)


def annotate_pair(
    left_rgb: np.ndarray,
    right_rgb: np.ndarray,
    analysis: FrameAnalysis,
    settings: Settings,
    caption: str = "",
) -> np.ndarray:
    """Both eyes side by side (BGR): masks, boxes, reference points and a line joining each stereo pair,
    with the image-plane figure of :func:`annotate_left` on the left eye."""
    left = annotate_left(left_rgb, analysis, settings, caption)
    right = cv2.cvtColor(np.ascontiguousarray(right_rgb), cv2.COLOR_RGB2BGR)
    for det in analysis.detections.right:
        colour = CLASS_COLOURS_BGR.get(det.label, (255, 255, 255))
        x1, y1, x2, y2 = (int(round(c)) for c in det.box)
        cv2.rectangle(right, (x1, y1), (x2, y2), colour, 2, cv2.LINE_AA)
        if det.point is not None:
            cv2.circle(right, (int(det.point[0]), int(det.point[1])), 4, colour, -1, cv2.LINE_AA)
    for eye, img in (("left", left), ("right", right)):
        for det in getattr(analysis.detections, eye):
            if det.mask is not None:
                _overlay_mask(img, det.mask, CLASS_COLOURS_BGR.get(det.label, (255, 255, 255)), 1.0)
    out = np.concatenate([left, right], axis=1)
    width = left.shape[1]
    for pair in analysis.pairing.pairs:
        a = (int(pair.left_px[0]), int(pair.left_px[1]))
        b = (int(pair.right_px[0]) + width, int(pair.right_px[1]))
        cv2.line(out, a, b, CLASS_COLOURS_BGR.get(pair.label, (255, 255, 255)), 1, cv2.LINE_AA)
    return out
