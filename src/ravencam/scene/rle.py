"""COCO run-length encoding of masks (the compressed string form pycocotools reads), and polygons.

Implemented here because the scene layer does not depend on pycocotools; the tests check it against
pycocotools bit for bit.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["encode_rle", "decode_rle", "rle_counts", "mask_polygons"]


def rle_counts(mask: np.ndarray, columns: tuple[int, int] | None = None) -> list[int]:
    """Run lengths of a ``(H, W)`` bool mask in column-major order, starting with a run of zeros.

    ``columns = (x0, x1)`` promises the mask is empty outside those columns (a speed-up only).
    """
    height, width = mask.shape
    x0, x1 = columns if columns is not None else (0, width)
    total = height * width
    padded = np.zeros(max(0, x1 - x0) * height + 2, np.int8)
    padded[1:-1] = mask[:, x0:x1].T.reshape(-1)
    bounds = np.flatnonzero(np.diff(padded)) + x0 * height  # alternately: a run of ones starts, ends
    if bounds.size == 0:
        return [total]
    counts = np.diff(np.concatenate([[0], bounds, [total]])).tolist()
    if counts[-1] == 0:  # pycocotools ends on the last run of ones
        counts.pop()
    return counts


def encode_rle(mask: np.ndarray, columns: tuple[int, int] | None = None) -> dict:
    """``{"size": [H, W], "counts": str}``: the compressed COCO RLE of a ``(H, W)`` bool mask."""
    counts = rle_counts(mask, columns)
    out = []
    for i, x in enumerate(counts):
        if i > 2:
            x -= counts[i - 2]
        more = True
        while more:
            c = x & 0x1F
            x >>= 5
            more = (x != -1) if (c & 0x10) else (x != 0)
            if more:
                c |= 0x20
            out.append(chr(c + 48))
    return {"size": [int(mask.shape[0]), int(mask.shape[1])], "counts": "".join(out)}


def decode_rle(rle: dict) -> np.ndarray:
    """The ``(H, W)`` bool mask of a compressed (string) or uncompressed (list) COCO RLE."""
    height, width = rle["size"]
    counts = rle["counts"]
    if isinstance(counts, str):
        parsed: list[int] = []
        p = 0
        while p < len(counts):
            x, k, more = 0, 0, True
            while more:
                c = ord(counts[p]) - 48
                x |= (c & 0x1F) << (5 * k)
                more = bool(c & 0x20)
                p += 1
                k += 1
                if not more and (c & 0x10):
                    x |= -1 << (5 * k)
            if len(parsed) > 2:
                x += parsed[-2]
            parsed.append(x)
        counts = parsed
    flat = np.zeros(height * width, bool)
    pos = 0
    for i, run in enumerate(counts):
        if i % 2:
            flat[pos : pos + run] = True
        pos += run
    return flat.reshape(width, height).T


def mask_polygons(mask: np.ndarray, min_points: int = 3) -> list[np.ndarray]:
    """Outer boundary polygons ``(K, 2)`` px of a mask's connected parts, through boundary pixel centres.

    Coordinates follow the continuous convention (pixel ``i`` spans ``[i, i + 1)``): vertices at ``i + 0.5``.
    """
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return [c.reshape(-1, 2).astype(np.float64) + 0.5 for c in contours if len(c) >= min_points]
