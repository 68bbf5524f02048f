"""COCO run-length encoding of masks (the compressed string form pycocotools reads), and polygons.

Implemented here because the scene layer does not depend on pycocotools; the tests check it against
pycocotools bit for bit.
"""

from __future__ import annotations

import cv2
import numpy as np

from ravencam.errors import InputError

__all__ = ["encode_rle", "decode_rle", "decode_rle_crop", "rle_counts", "mask_polygons"]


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


def _parse_counts(counts: str) -> np.ndarray:
    """The run lengths of a compressed COCO counts string (pycocotools' ``rleFrString``), vectorised:
    5 bits a character, the 0x20 bit marks more characters of one number, the last one's 0x10 bit its
    sign; from the fourth number on, each is stored as its difference from the one two before it.

    Raises:
        InputError: a character outside the code, or the string ends inside a number.
    """
    try:
        c = np.frombuffer(counts.encode("ascii"), np.uint8).astype(np.int64) - 48
    except UnicodeEncodeError as err:
        raise InputError(f"RLE counts {counts[:20]!r}…: not a COCO counts string (ASCII '0'…'o')") from err
    if c.size == 0:
        return np.zeros(0, np.int64)
    if c.min() < 0 or c.max() > 63:
        raise InputError(f"RLE counts {counts[:20]!r}: a character outside '0'…'o', not a COCO counts string")
    if c[-1] & 0x20:
        raise InputError(f"RLE counts {counts[-20:]!r}: the string ends inside a number (cut short?)")
    ends = np.flatnonzero((c & 0x20) == 0)  # the last character of each number
    starts = np.concatenate([[0], ends[:-1] + 1])
    digit = np.arange(c.size) - np.repeat(starts, ends - starts + 1)  # each character's place in its number
    x = np.add.reduceat((c & 0x1F) << (5 * digit), starts)
    negative = (c[ends] & 0x10) != 0
    x[negative] -= np.int64(1) << (5 * (ends[negative] - starts[negative] + 1))
    # undo the differences: x[i] += x[i − 2] for i > 2, i.e. a running sum over each parity from 1 and 2
    x[1::2] = np.cumsum(x[1::2])
    x[2::2] = np.cumsum(x[2::2])
    return x


def decode_rle(rle: dict, columns: tuple[int, int] | None = None) -> np.ndarray:
    """The ``(H, W)`` bool mask of a compressed (string) or uncompressed (list) COCO RLE.

    ``columns = (x0, x1)``: only those columns are decoded, the others are left empty (a mask's crop at
    the cost of the crop, not of the image).

    Raises:
        InputError: the counts are no COCO RLE of that size (see :func:`decode_rle_crop`).
    """
    height, width = (int(v) for v in rle["size"])
    out = np.zeros((height, width), bool)
    crop, (x0, y0) = decode_rle_crop(rle, columns)
    out[y0 : y0 + crop.shape[0], x0 : x0 + crop.shape[1]] = crop
    return out


def decode_rle_crop(rle: dict, columns: tuple[int, int] | None = None) -> tuple[np.ndarray, tuple[int, int]]:
    """The smallest crop ``(h, w)`` bool holding all of the RLE's mask (within ``columns = (x0, x1)``
    where given) and its top-left corner ``(x, y)`` px in the image; ``(0, 0)`` at ``(0, 0)`` for an
    empty mask. It costs the object's columns, not the image.

    Raises:
        InputError: a counts string that is not COCO's code or ends inside a number, a negative run, or
            runs that sum to more than the size's ``H · W`` pixels.
    """
    height = int(rle["size"][0])
    counts = rle["counts"]
    if isinstance(counts, bytes):
        counts = counts.decode("ascii")
    runs = _parse_counts(counts) if isinstance(counts, str) else np.asarray(counts, np.int64).reshape(-1)
    total = height * int(rle["size"][1])
    if runs.size and (int(runs.min()) < 0 or int(runs.sum()) > total):
        raise InputError(
            f"RLE counts: a run of {int(runs.min())} px; runs are lengths, 0 or more"
            if int(runs.min()) < 0
            else f"RLE counts: the runs sum to {int(runs.sum())} px, more than the {total} px of its size "
            f"{list(rle['size'])}"
        )
    empty = np.zeros((0, 0), bool), (0, 0)
    if runs.size < 2 or height == 0:
        return empty
    bounds = np.cumsum(runs)  # column-major: runs of ones are [bounds[2i], bounds[2i + 1])
    # the columns from the first run of ones to the last
    x0, x1 = int(bounds[0]) // height, -(-int(bounds[2 * (runs.size // 2) - 1]) // height)
    if columns is not None:
        x0, x1 = max(x0, columns[0]), min(x1, columns[1])
    if x1 <= x0:
        return empty
    lo, hi = x0 * height, x1 * height
    starts = np.clip(bounds - runs, lo, hi)  # the runs cut to the columns, alternately zeros and ones
    lengths = np.clip(bounds, lo, hi) - starts
    ones = np.repeat(np.arange(runs.size) % 2 == 1, lengths)
    flat = np.zeros(hi - lo, bool)
    flat[: ones.size] = ones
    crop = flat.reshape(x1 - x0, height).T
    rows = np.flatnonzero(crop.any(axis=1))
    cols = np.flatnonzero(crop.any(axis=0))
    if rows.size == 0:
        return empty
    return crop[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1], (x0 + int(cols[0]), int(rows[0]))


def mask_polygons(mask: np.ndarray, min_points: int = 3) -> list[np.ndarray]:
    """Outer boundary polygons ``(K, 2)`` px of a mask's connected parts, through boundary pixel centres.

    Coordinates follow the continuous convention (pixel ``i`` spans ``[i, i + 1)``): vertices at ``i + 0.5``.
    """
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return [c.reshape(-1, 2).astype(np.float64) + 0.5 for c in contours if len(c) >= min_points]
