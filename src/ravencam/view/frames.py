"""The images of the view: an eye annotated as in ``ravencam demo``'s frames, scaled and JPEG-encoded."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from ravencam.pipeline.annotate import CLASS_COLOURS_BGR, annotate_left

__all__ = ["JPEG_QUALITY", "VIEW_WIDTH_PX", "annotate_eye", "encode_jpeg", "schematic"]

VIEW_WIDTH_PX = 640  # frames are sent at this width (half of the 1280 px eye): enough to judge, cheap to send
JPEG_QUALITY = 80


def annotate_eye(
    image_rgb: np.ndarray,
    eye: str,
    analysis: Any,
    detections: Any,
    settings: Any,
    width_px: int = VIEW_WIDTH_PX,
) -> np.ndarray:
    """``(h, w, 3)`` BGR at ``width_px`` (never up). Left: the paper's image-plane figure (centre, centroid,
    tolerance, ring) and the detections (:func:`~ravencam.pipeline.annotate.annotate_left`); right: that
    eye's detections. The image is scaled first, so drawing costs a quarter of full size."""
    h, w = image_rgb.shape[:2]
    if w > width_px:
        image_rgb = cv2.resize(image_rgb, (width_px, round(h * width_px / w)), interpolation=cv2.INTER_AREA)
    if eye == "left":
        return annotate_left(image_rgb, analysis, settings)
    img = cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2BGR)
    scale = img.shape[1] / settings.camera.width
    for det in getattr(detections, "right", ()) or ():
        _box(img, det.label, det.box, det.point, scale)
    return img


def _box(img: np.ndarray, label: str, box, point, scale: float) -> None:
    colour = CLASS_COLOURS_BGR.get(label, (255, 255, 255))
    x1, y1, x2, y2 = (round(c * scale) for c in box)
    cv2.rectangle(img, (x1, y1), (x2, y2), colour, 2, cv2.LINE_AA)
    if point is not None:
        cv2.circle(img, (int(point[0] * scale), int(point[1] * scale)), 4, colour, -1, cv2.LINE_AA)


def schematic(line: dict[str, Any], eye: str, settings: Any) -> np.ndarray:
    """A recorded step without its image: the logged detections of ``eye`` on a grey field, BGR."""
    cam = settings.camera
    img = np.full((cam.height, cam.width, 3), 60, np.uint8)
    for det in (line.get("detections") or {}).get(eye, []):
        _box(img, det.get("label", ""), det["box"], det.get("point"), 1.0)
    cv2.circle(img, (int(cam.cx), int(cam.cy)), 6, (0, 0, 0), -1, cv2.LINE_AA)
    cv2.putText(
        img,
        f"step {line.get('index')}: no recorded image",
        (20, 40),
        cv2.FONT_HERSHEY_SIMPLEX,
        1.0,
        (230, 230, 230),
        2,
        cv2.LINE_AA,
    )
    return img


def encode_jpeg(image_bgr: np.ndarray, width_px: int = VIEW_WIDTH_PX, quality: int = JPEG_QUALITY) -> bytes:
    """The image scaled to ``width_px`` (never up) and JPEG-encoded."""
    h, w = image_bgr.shape[:2]
    if w > width_px:
        image_bgr = cv2.resize(image_bgr, (width_px, round(h * width_px / w)), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # cv2 only fails on an empty or malformed array
        raise ValueError(f"cannot JPEG-encode an image of shape {image_bgr.shape}")
    return buf.tobytes()
