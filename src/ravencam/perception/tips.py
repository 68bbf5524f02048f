"""The jaw tip of a grasper from its mask: the end away from where the shaft enters the view."""

from __future__ import annotations

import numpy as np

__all__ = ["jaw_tip"]


def jaw_tip(mask: np.ndarray, band_px: float = 1.0) -> tuple[float, float] | None:
    """The jaw tip ``(x, y)`` px (pixel edges at integers) of a binary grasper mask ``(H, W)``.

    The shaft's entry is the mean of the mask's pixels on the image border; a mask that touches no border
    enters at the end of its principal axis nearer to the border. The tip is the mean of the mask pixels
    within ``band_px`` of the largest distance from the entry (one pixel would jitter from frame to frame).
    Returns None for an empty mask.
    """
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    h, w = mask.shape
    pts = np.stack([xs, ys], axis=1).astype(np.float64) + 0.5
    on_border = (xs == 0) | (xs == w - 1) | (ys == 0) | (ys == h - 1)
    if on_border.any():
        entry = pts[on_border].mean(axis=0)
    else:
        centred = pts - pts.mean(axis=0)
        axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        proj = centred @ axis
        ends = pts[[np.argmin(proj), np.argmax(proj)]]
        to_border = np.minimum.reduce([ends[:, 0], w - ends[:, 0], ends[:, 1], h - ends[:, 1]])
        entry = ends[np.argmin(to_border)]
    dist = np.linalg.norm(pts - entry, axis=1)
    far = pts[dist >= dist.max() - band_px]
    x, y = far.mean(axis=0)
    return float(x), float(y)
