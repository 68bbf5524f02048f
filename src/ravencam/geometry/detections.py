"""Detections of one stereo pair: the contract between perception and geometry."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Detection", "StereoDetections", "POINT_MARGIN_PX", "reference_points"]

# How far a reference point may lie outside its own box, px: the jaw tip of a mask is inside the mask's
# box, so anything beyond rounding is a detection that contradicts itself.
POINT_MARGIN_PX = 2.0


@dataclass(frozen=True)
class Detection:
    """One detected object in one eye, in pixels of the original image.

    ``box`` is ``(x1, y1, x2, y2)`` px with x1 < x2 and y1 < y2; ``point`` the optional reference point
    ``(x, y)`` px (for graspers the jaw tip); ``mask`` an optional COCO RLE dict, carried, not used here.
    A tracked object (docs/closed-loop.md, Tracking) also has ``age_s``, the time since the detection
    behind it was captured, and ``quality`` in 0 … 1; both None for a detection of this very frame.
    """

    label: str
    score: float
    box: tuple[float, float, float, float]
    point: tuple[float, float] | None = None
    mask: dict[str, Any] | None = field(default=None, compare=False, repr=False)
    age_s: float | None = field(default=None, compare=False)
    quality: float | None = field(default=None, compare=False)

    @property
    def box_centre(self) -> tuple[float, float]:
        x1, y1, x2, y2 = self.box
        return 0.5 * (x1 + x2), 0.5 * (y1 + y2)

    def point_outside_box(self, margin_px: float = POINT_MARGIN_PX) -> bool:
        """True when ``point`` lies more than ``margin_px`` outside ``box`` (a self-contradictory detection:
        its point, not its box, would be triangulated and drive the arm)."""
        if self.point is None:
            return False
        x, y = self.point
        x1, y1, x2, y2 = self.box
        return not (x1 - margin_px <= x <= x2 + margin_px and y1 - margin_px <= y <= y2 + margin_px)

    def touches_border(self, width: int, height: int, margin_px: float = 1.0) -> bool:
        """True when the box touches the image border (its centre is then not the object's centre)."""
        x1, y1, x2, y2 = self.box
        return x1 <= margin_px or y1 <= margin_px or x2 >= width - margin_px or y2 >= height - margin_px

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"label": self.label, "score": self.score, "box": list(self.box)}
        if self.point is not None:
            out["point"] = list(self.point)
        if self.mask is not None:
            out["mask"] = self.mask
        if self.age_s is not None:
            out["age_s"] = round(self.age_s, 4)
        if self.quality is not None:
            out["quality"] = round(self.quality, 3)
        return out


@dataclass(frozen=True)
class StereoDetections:
    """Detections of both eyes of one rectified stereo pair."""

    left: tuple[Detection, ...]
    right: tuple[Detection, ...]

    def to_json(self) -> dict[str, Any]:
        return {"left": [d.to_json() for d in self.left], "right": [d.to_json() for d in self.right]}


def reference_points(
    detections: tuple[Detection, ...] | list[Detection],
    width: int,
    height: int,
    boxes: np.ndarray | None = None,
    points: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Reference point of each detection and whether it is unusable for triangulation.

    The reference point is ``point`` when present, else the box centre (the paper's choice). A box that
    touches the image border and carries no ``point`` is ``truncated``: its centre is not the same
    physical point in both eyes.

    ``boxes`` ``(N, 4)`` and ``points`` ``(N, 2)`` (NaN where a detection has none) may be passed when
    the caller has built them already.

    Returns:
        points ``(N, 2)`` px, truncated ``(N,)`` bool.
    """
    if boxes is None:
        boxes = np.array([d.box for d in detections], dtype=np.float64).reshape(-1, 4)
    if points is None:
        points = np.array(
            [d.point if d.point is not None else (np.nan, np.nan) for d in detections], dtype=np.float64
        ).reshape(-1, 2)
    has_point = ~np.isnan(points[:, 0])
    pts = np.where(has_point[:, None], points, 0.5 * (boxes[:, :2] + boxes[:, 2:]))
    margin = 1.0  # as Detection.touches_border
    border = (
        (boxes[:, 0] <= margin)
        | (boxes[:, 1] <= margin)
        | (boxes[:, 2] >= width - margin)
        | (boxes[:, 3] >= height - margin)
    )
    return pts, border & ~has_point
