"""Find an object detected in one eye of a rectified pair in the other eye: normalised cross-correlation
along the epipolar band, within a disparity range, with sub-pixel refinement and a score.

In a rectified pair a point at column ``x_left`` of the left eye lies on the same row of the right eye, at
``x_right = x_left − d``, with the disparity ``d = fx · baseline / depth`` (docs/design.md, Camera basis;
docs/geometry.md). :func:`match_boxes` slides each left box (or its mask) along its rows of the right
image over ``d ∈ [lo, hi]``, in grey and, where grey finds no single peak, in colour (and where the
whole window finds nothing, its part that the right eye sees where the right eye's border cuts it, or
its quadrants: two that agree place it); the correlation's peak, refined by a parabola through it and
its two neighbours, places the object, the peak value is its score, and a slanted window fitted around
the peak (a disparity plane, :class:`Plane`, each of the window's faces by colour weighed by its area)
gives the disparity at a point. :func:`complete_stereo`
uses it to build the other eye's detection of every object seen in one eye only (the
``perception.stereo`` modes of docs/closed-loop.md), matching a tool by the window around its jaw tip
(placed by the square around the tip where that window is not placed alone); in the loop with
``perception.match_from_tracks``, a :class:`DisparityHint` per tracked object narrows each search to
near where the object was.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any, NamedTuple

import cv2
import numpy as np

from ravencam.config.camera import StereoCamera
from ravencam.config.rules import PairingConfig
from ravencam.config.settings import Settings
from ravencam.errors import InputError
from ravencam.geometry.detections import Detection, StereoDetections
from ravencam.scene.rle import decode_rle_crop

__all__ = [
    "MIN_SCORE",
    "SAME_OBJECT_IOU",
    "complete_stereo",
    "DisparityHint",
    "detection_mask",
    "disparity_range_px",
    "match_boxes",
    "match_detections",
    "Matches",
    "Plane",
    "shifted_detection",
]

MIN_SCORE = 0.4  # zero-mean NCC below which a peak is not trusted
MAX_TEMPLATE_ROWS = 96  # taller boxes are sampled on every k-th row: rows add no horizontal information
TIP_WINDOW_PX = 32  # half size of the window matched around a reference point (a grasper's jaw tip)
TIP_MIN_MASK_SHARE = 0.2  # a tip window whose mask covers less than this moves onto the mask
COARSE_MIN_PX = 16  # a window or range of shifts under this is searched at full size only
COARSE_REFINE_PX = 3  # the full-size search spans the coarse peak's shift ± this
UNIQUE_MARGIN = 0.1  # a second peak (outside the best one's lobe) within this of its score: ambiguous
RIM_PX = 3  # masks grow by this much: the silhouette's edge moves with the object, its inside is often flat
HINT_MARGIN_PX = 10.0  # a hinted search spans the hint ± this, or ± HINT_MARGIN_SHARE of it if that is more
HINT_MARGIN_SHARE = 0.1
HINT_MIN_IOU = 0.3  # a hint belongs to a detection of its class whose box it overlaps this much
SAME_OBJECT_IOU = 0.5  # two boxes of a class in one eye overlapping this much are one object (NMS's)
SPLIT_MIN_PX = 8.0  # a window whose quadrants would have a side shorter than this is not split
SPLIT_AGREE_PX = 5.0  # two quadrants agree within this, or SPLIT_AGREE_SHARE of their disparity if more
SPLIT_AGREE_SHARE = 0.1
CUT_MIN_PX = 16  # a window cut by the right eye's left border is searched in parts at least this wide
CUT_OVERLAP_PX = 4  # a part's peak counts this far into the disparities the larger window searched
CUT_AGREE_PX = 3.0  # a part's answer stands where all the columns inside at it find it within this
CUT_MIN_SCORE = 0.7  # and where it scores this: a part of a window fits chance places more often
CUT_RETRY_SCORE = 0.6  # a window whose range the border cut, placed below this score, is searched cut too, …
CUT_BETTER = 0.2  # … and its cut part's answer taken where it scores this much more
CONTEXT_MIN_SCORE = 0.7  # a jaw tip's context holds other depths' background: trusted from this only
PLANE_ITERATIONS = 20  # at most this many Gauss–Newton steps of the slanted-window refinement
REWEIGHT_STEPS = (2, 5)  # the steps [from, to) on which the refinement's robust weights are renewed
PLANE_MAX_SHIFT_PX = 6.0  # how far the refinement may move from the search's peak (else the peak stands)
PLANE_MAX_SLOPE = 0.25  # px of disparity per px across the window: steeper is no surface the pair can show
CONVERGED_PX = 0.01  # a step that moves the plane less than this anywhere in the window ends the fit
PLANE_MAX_PIXELS = 1024  # larger windows are refined on every k-th row and column
TUKEY_C = 4.685  # Tukey's biweight: residuals beyond this many robust sigmas weigh nothing
FACE_MIN_PX = 60  # a part of a window in one colour counts as a face from this many pixels on
FACE_DEPTH = 2  # a window is split by colour into faces, and each face again: two levels
FACE_MAX_SCALE = 8.0  # a face's weight in the plane's fit moves by at most this factor either way


class DisparityHint(NamedTuple):
    """Where an object was a moment ago: its class, its box ``(x0, y0, x1, y1)`` px in the left eye and
    its disparity px (a track's, carried to the frame being matched)."""

    label: str
    box_left: tuple[float, float, float, float]
    disparity_px: float


def disparity_range_px(camera: StereoCamera, pairing: PairingConfig) -> tuple[float, float]:
    """The disparities ``(lo, hi)`` px that the depths a pair may imply (``pairing.min_depth_mm`` …
    ``max_depth_mm``) allow: ``d = fx · baseline_mm / depth_mm``."""
    f_b = camera.fx * camera.baseline_mm
    return f_b / pairing.max_depth_mm, f_b / pairing.min_depth_mm


def _check_image(image: Any, what: str) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.size == 0:
        shape = getattr(image, "shape", None)
        raise InputError(f"{what}: expected a non-empty (H, W, 3) uint8 RGB image, got shape {shape}")
    if image.dtype != np.uint8:
        raise InputError(f"{what}: expected uint8 pixels, got {image.dtype}")
    return image


def _check_boxes(boxes: Any, width: int, height: int) -> np.ndarray:
    b = np.asarray(boxes, dtype=np.float64)
    if b.size == 0:
        return b.reshape(0, 4)
    if b.ndim != 2 or b.shape[1] != 4:
        raise InputError(f"boxes_left_px: expected an (N, 4) array of x0, y0, x1, y1, got shape {b.shape}")
    eps = 1e-6
    for k, (x0, y0, x1, y1) in enumerate(b):
        if not np.isfinite([x0, y0, x1, y1]).all() or not (x1 > x0 and y1 > y0):
            raise InputError(
                f"boxes_left_px[{k}] = {[x0, y0, x1, y1]} is not a box (x0 < x1, y0 < y1, finite)"
            )
        if x0 < -eps or y0 < -eps or x1 > width + eps or y1 > height + eps:
            raise InputError(
                f"boxes_left_px[{k}] = {[float(x0), float(y0), float(x1), float(y1)]} lies outside the "
                f"{width} × {height} px image"
            )
    return b


def _peak_subpixel(r: np.ndarray, k: int) -> float:
    """Offset in (−0.5, 0.5) of the parabola's vertex through ``r[k−1], r[k], r[k+1]``."""
    if k <= 0 or k >= len(r) - 1:
        return 0.0
    a, b, c = float(r[k - 1]), float(r[k]), float(r[k + 1])
    den = a - 2.0 * b + c
    if den >= 0:  # not a maximum (flat or a saddle)
        return 0.0
    return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))


class _Pair(NamedTuple):
    """A rectified pair as the matcher reads it: the RGB ``(H, W, 3)`` uint8 images (the search converts
    its windows to grey, the slanted-window refinement compares colour)."""

    left_rgb: np.ndarray
    right_rgb: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` px."""
        return self.left_rgb.shape[:2]


def _pair(left_rgb: Any, right_rgb: Any) -> _Pair:
    left, right = _check_image(left_rgb, "left_rgb"), _check_image(right_rgb, "right_rgb")
    if left.shape != right.shape:
        raise InputError(
            f"left_rgb is {left.shape[1]} × {left.shape[0]} px, right_rgb {right.shape[1]} × "
            f"{right.shape[0]} px; a rectified pair has one size"
        )
    return _Pair(left, right)


class Plane(NamedTuple):
    """A window's disparity as a plane: ``d(x, y) = disparity_px + slope_x · (x − x_px) + slope_y ·
    (y − y_px)`` px, slopes in px of disparity per px (a surface slanted in depth)."""

    disparity_px: float
    slope_x: float
    slope_y: float
    x_px: float
    y_px: float

    def at(self, x_px: float, y_px: float) -> float:
        """The disparity px at ``(x_px, y_px)`` of the left image."""
        return self.disparity_px + self.slope_x * (x_px - self.x_px) + self.slope_y * (y_px - self.y_px)


def _refine_plane(
    pair: _Pair,
    x0: int,
    y0: int,
    x1: int,
    y1: int,
    mask: np.ndarray | None,
    d_peak: float,
    parts: tuple[np.ndarray, int] | None = None,
) -> Plane | None:
    """The disparity plane of the window ``[x0, x1) × [y0, y1)`` (its ``mask``'s pixels) that best maps
    the left eye onto the right, from the search's answer ``d_peak``: Gauss–Newton on
    ``left(x, y) = gain_c · right(x − d(x, y), y) + offset_c`` per colour channel, residuals weighed by
    Tukey's biweight (a glare seen by one eye weighs nothing; a rim of background would still bias the
    plane through its small residuals, so detections are fitted on their mask as drawn). The search's
    shift fits one disparity to a window whose surface spans several (a block's slanted face, a jaw): its
    answer is the texture's average, not the disparity at a point; the plane gives the disparity at the
    reference point. ``parts``: the window's faces (:func:`_faces`: labels and the step of their grid),
    or None; each face then counts by its area, not its contrast (:func:`_balanced`).
    None where it fails (singular, moves more than ``PLANE_MAX_SHIFT_PX`` or slants beyond
    ``PLANE_MAX_SLOPE``)."""
    stride = _stride(x0, y0, x1, y1)
    ys, xs = np.mgrid[y0:y1:stride, x0:x1:stride]
    keep = np.ones(xs.shape, bool) if mask is None else mask[y0:y1:stride, x0:x1:stride].astype(bool)
    xs, ys = xs[keep].astype(np.float32), ys[keep]
    n = xs.size
    if n < 20:
        return None
    group = None
    if parts is not None:  # each sampled pixel's face, on the labels' grid
        labels, face_step = parts
        group = labels[(ys - y0) // face_step, (xs.astype(np.int64) - x0) // face_step]
    left = pair.left_rgb[y0:y1:stride, x0:x1:stride][keep].astype(np.float32)  # (n, 3)
    # the right eye's rows of the window, over the columns a plane within bounds can reach
    width = pair.right_rgb.shape[1]
    reach = PLANE_MAX_SHIFT_PX + PLANE_MAX_SLOPE * max(x1 - x0, y1 - y0) + 2.0
    c0, c1 = max(0, math.floor(x0 - d_peak - reach)), min(width, math.ceil(x1 - d_peak + reach))
    if c1 - c0 < 3:
        return None
    # only the sampled rows: the remap reads whole rows, and the gradient runs along them
    right = pair.right_rgb[y0:y1:stride, c0:c1].astype(np.float32)
    right_dx = np.gradient(right, axis=1)
    row = ((ys - y0) // stride).astype(np.float32)[None, :]
    xc, yc = float(xs.mean()), float(ys.mean())
    dx, dy = xs - xc, ys.astype(np.float32) - yc
    d, slope_x, slope_y = d_peak, 0.0, 0.0
    gain, offset = np.ones(3, np.float32), np.zeros(3, np.float32)
    weight = np.ones((n, 3), np.float32)
    basis = np.stack([np.ones_like(dx), dx, dy], axis=1)  # (n, 3): ∂d(x, y)/∂(d, slope_x, slope_y)
    half = n * 3 // 2  # the robust sigma's median: the middle one or two of the 3n residuals
    cols = np.empty((n, 25), np.float32)  # the normal equations' columns, filled on each step
    diag = np.arange(3, 6)  # the gains' rows; the offsets' are 3 further
    for step in range(PLANE_ITERATIONS):
        col = (xs - (d + slope_x * dx + slope_y * dy) - c0)[None, :]
        r_at = cv2.remap(right, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
        r_dx = cv2.remap(right_dx, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
        res = left - gain * r_at - offset  # (n, 3)
        # the first steps bring the fit near (weighing its residuals before would judge noise); the
        # weights then settle and are held, since a fit whose weights change on every step wanders (its
        # answer moved by 0.1 px from step 5 to 15) where one with held weights converges in a few more
        if REWEIGHT_STEPS[0] <= step < REWEIGHT_STEPS[1]:
            a = np.abs(res)
            mid = np.partition(a.reshape(-1), (half - 1, half))[half - 1 : half + 1]
            sigma = max(0.5, 1.4826 * float(mid[1] if (3 * n) % 2 else mid.mean()))
            u = np.minimum(a / (TUKEY_C * sigma), 1.0)
            weight = (1.0 - u * u) ** 2
        if group is not None and (step == 0 or REWEIGHT_STEPS[0] <= step < REWEIGHT_STEPS[1]):
            weight = _balanced(weight, gain * r_dx, group)
        # the normal equations JᵀWJ δ = −JᵀW res of the 9 parameters (d, slopes, gain_c, offset_c), by
        # blocks: ∂res/∂(d, slopes) = g · basis with g = gain · ∂right/∂x, ∂res/∂gain_c = −right_c,
        # ∂res/∂offset_c = −1, and the channels' gains and offsets do not meet; every block is a sum over
        # pixels of basis × a column, so one product gives them all (basis's first column sums)
        g = gain * r_dx
        wg = weight * g
        wr = weight * r_at
        cols[:, 0:3] = np.einsum("ij,ij->i", wg, g)[:, None] * basis
        np.multiply(wg, r_at, out=cols[:, 3:6])
        cols[:, 6:9] = wg
        cols[:, 9] = np.einsum("ij,ij->i", wg, res)
        np.multiply(wr, r_at, out=cols[:, 10:13])
        cols[:, 13:16] = wr
        cols[:, 16:19] = weight
        np.multiply(wr, res, out=cols[:, 19:22])
        np.multiply(weight, res, out=cols[:, 22:25])
        blocks = (basis.T @ cols).astype(np.float64)  # (3, 25)
        total = blocks[0]
        h = np.zeros((9, 9))
        h[:3, :3] = blocks[:, 0:3]
        h[:3, 3:6] = -blocks[:, 3:6]
        h[:3, 6:9] = -blocks[:, 6:9]
        h[3:, :3] = h[:3, 3:].T
        h[diag, diag] = total[10:13]
        h[diag, diag + 3] = h[diag + 3, diag] = total[13:16]
        h[diag + 3, diag + 3] = total[16:19]
        b = np.concatenate([blocks[:, 9], -total[19:22], -total[22:25]])
        try:
            delta = -np.linalg.solve(h + 1e-6 * np.eye(9), b)
        except np.linalg.LinAlgError:
            return None
        d, slope_x, slope_y = d + float(delta[0]), slope_x + float(delta[1]), slope_y + float(delta[2])
        gain, offset = gain + delta[3:6], offset + delta[6:9]
        if not math.isfinite(d) or abs(d - d_peak) > PLANE_MAX_SHIFT_PX:
            return None
        if (
            step >= REWEIGHT_STEPS[1] - 1  # a fit whose weights will still change has not converged
            and abs(delta[0]) < CONVERGED_PX
            and max(abs(delta[1]), abs(delta[2])) * (x1 - x0 + y1 - y0) < CONVERGED_PX
        ):
            break
    if not (max(abs(slope_x), abs(slope_y)) <= PLANE_MAX_SLOPE and float(gain.min()) > 0.1):  # NaN fails
        return None
    return Plane(d, slope_x, slope_y, xc, yc)


def _balanced(weight: np.ndarray, g: np.ndarray, group: np.ndarray) -> np.ndarray:
    """``weight`` ``(n, 3)`` rescaled per ``group`` ``(n,)`` int (a face of the window) so that each
    group's share of what places the plane (its sum of ``weight · g²``, ``g`` ``(n, 3)`` the gradients
    along x) is its share of the pixels, within ``FACE_MAX_SCALE`` either way (a face nearly flat
    stays a weak voice: its noise would place the plane).

    One plane fitted to a window of two surfaces (a block's lit top and its shaded side, a ring's inner
    wall) is the one that best aligns their texture and edges: it follows the face with the most
    contrast, and its disparity at the window's centre is that face's, read beyond it. The renderer's
    truth of an object's disparity (and a depth an object is placed at) is its visible surface's, every
    pixel alike: weighed so, the plane is near the least-squares plane of the surface (test scenes,
    the renderer's objects: 0.576 → 0.483 px median, docs/closed-loop-log.md)."""
    info = (weight * g * g).sum(axis=1)
    n_of = np.bincount(group).astype(np.float64)
    info_of = np.bincount(group, weights=info)
    total, n = float(info_of.sum()), float(group.size)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(info_of > 0, (n_of / n) * total / info_of, 1.0)
    scale = np.clip(scale, 1.0 / FACE_MAX_SCALE, FACE_MAX_SCALE).astype(np.float32)
    return weight * scale[group][:, None]


def _two_colours(rgb: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The pixels ``keep`` ``(h, w)`` bool of ``rgb`` ``(h, w, 3)`` uint8 split in two by colour: Otsu's
    threshold (the split with the least variance within its two sides, two-means' aim, found at once)
    on the colours' principal axis; ``(h, w)`` bool, True for the side beyond it (False outside
    ``keep``). Deterministic, and one dimension: a window's faces differ most in their shade."""
    sample = rgb[keep][:: max(1, int(np.count_nonzero(keep)) // 2048)].astype(np.float32)
    mean = sample.mean(axis=0)
    _, _, vt = np.linalg.svd(sample - mean, full_matrices=False)
    t = (rgb.astype(np.float32) - mean) @ vt[0]  # (h, w)
    inside = t[keep]
    lo, span = float(inside.min()), float(inside.max() - inside.min())
    if span < 1e-3:  # one colour
        return np.zeros(keep.shape, bool)
    t8 = np.clip(np.round((t - lo) * (255.0 / span)), 0, 255).astype(np.uint8)
    threshold, _ = cv2.threshold(t8[keep].reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return (t8 > threshold) & keep


def _stride(x0: int, y0: int, x1: int, y1: int) -> int:
    """The step between the rows and columns that the plane's fit samples of the window ``[x0, x1) ×
    [y0, y1)``: about ``PLANE_MAX_PIXELS`` of them in all."""
    return max(1, math.ceil(math.sqrt((x1 - x0) * (y1 - y0) / PLANE_MAX_PIXELS)))


def _faces(
    pair: _Pair, x0: int, y0: int, x1: int, y1: int, mask: np.ndarray | None
) -> tuple[np.ndarray, int] | None:
    """The window ``[x0, x1) × [y0, y1)``'s parts by colour, as its faces: int32 labels on its every
    ``step``-th row and column (twice as fine as the plane's fit samples it, :func:`_stride`), 0 outside
    ``mask`` ``(H, W)`` bool (or None: the whole window), and ``step``. The window's pixels are split in
    two by colour (:func:`_two_colours`); each connected part of at least ``FACE_MIN_PX`` is a face, and
    is split so again, ``FACE_DEPTH`` times in all (smaller parts stay with the part they came from).
    None where the window holds a single face."""
    step = max(1, _stride(x0, y0, x1, y1) // 2)
    rgb = pair.left_rgb[y0:y1:step, x0:x1:step]
    keep = np.ones(rgb.shape[:2], bool) if mask is None else mask[y0:y1:step, x0:x1:step].astype(bool)
    min_px = FACE_MIN_PX / step**2
    label = keep.astype(np.int32)
    count = 1
    todo = [((0, 0, keep.shape[1], keep.shape[0]), keep, FACE_DEPTH)]  # (bounds in the window, pixels)
    while todo:
        (bx, by, bw, bh), part, depth = todo.pop()
        if depth <= 0 or np.count_nonzero(part) < 2 * min_px:
            continue
        beyond = _two_colours(rgb[by : by + bh, bx : bx + bw], part)
        if not beyond.any():  # one colour: nothing to split
            continue
        for side in (beyond, part & ~beyond):
            _, parts, stats, _ = cv2.connectedComponentsWithStats(side.astype(np.uint8), connectivity=8)
            for k in np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= min_px) + 1:
                sx, sy, sw, sh = (int(v) for v in stats[k, :4])
                piece = parts[sy : sy + sh, sx : sx + sw] == k  # the crumbs stay where they were
                count += 1
                label[by + sy : by + sy + sh, bx + sx : bx + sx + sw][piece] = count
                todo.append(((bx + sx, by + sy, sw, sh), piece, depth - 1))
    return (label, step) if count > 1 else None


def _grey(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


def _unique_peak(r: np.ndarray, min_score: float) -> int | None:
    """The index of ``r``'s peak, None where it scores below ``min_score``, lies at the range's end or a
    second peak (outside the best one's own lobe) comes within ``UNIQUE_MARGIN`` of it."""
    k = int(np.argmax(r))
    score = float(r[k])
    if score < min_score or k == 0 or k == len(r) - 1:
        return None
    # the peak's own lobe: from it down to the first rise on each side
    a, b = k, k
    while a > 0 and r[a - 1] <= r[a]:
        a -= 1
    while b < len(r) - 1 and r[b + 1] <= r[b]:
        b += 1
    away = np.concatenate([r[:a], r[b + 1 :]])
    if away.size and float(away.max()) > score - UNIQUE_MARGIN:  # two places fit alike: say neither
        return None
    return k


def _match_one(
    pair: _Pair,
    box: np.ndarray,
    mask: np.ndarray | None,
    lo: float,
    hi: float,
    min_score: float,
    fit_mask: np.ndarray | None = None,
) -> tuple[Plane | None, float]:
    """The disparity plane of ``box`` (its mask's pixels) and the search's score; None where nothing
    scores ``min_score``, the peak lies at the range's end or a second place fits alike. ``fit_mask``:
    the pixels the whole window's plane is fitted on, where not ``mask``'s (:func:`_match_whole`).

    Where the whole window finds nothing, its four quadrants are matched alone, and two of them that
    agree (their planes within ``max(SPLIT_AGREE_PX, SPLIT_AGREE_SHARE · d)`` at the window's centre) give
    the better one's plane: a near object shows each eye other faces, so no window of one eye is the
    other's as a whole, while a part of it (a block's top face) still is; one quadrant alone is not
    trusted (a part finds more places that fit alike than the whole). The quadrants' planes are fitted on
    ``mask``: they are what must agree, and a quarter of a thin jaw holds few of its drawn pixels (fitted
    on those, two quadrants of a grasper that agreed no longer did, and it went unplaced)."""
    plane, score = _match_whole(pair, box, mask, (lo, hi), min_score, fit_mask=fit_mask)
    if plane is not None:
        return plane, score
    x0, y0, x1, y1 = (float(v) for v in box)
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    if xm - x0 < SPLIT_MIN_PX or ym - y0 < SPLIT_MIN_PX:
        return None, score
    found = []
    for quarter in ((x0, y0, xm, ym), (xm, y0, x1, ym), (x0, ym, xm, y1), (xm, ym, x1, y1)):
        q_plane, q_score = _match_whole(
            pair, np.array(quarter), mask, (lo, hi), min_score, cut=False, faces=False
        )
        if q_plane is not None:
            found.append((q_score, q_plane.at(xm, ym), q_plane))
    best = None
    for k, (s_a, d_a, p_a) in enumerate(found):
        for s_b, d_b, p_b in found[k + 1 :]:
            if abs(d_a - d_b) <= max(SPLIT_AGREE_PX, SPLIT_AGREE_SHARE * max(d_a, d_b)):
                pick = (s_a, p_a) if s_a >= s_b else (s_b, p_b)
                if best is None or pick[0] > best[0]:
                    best = pick
    if best is None:
        return None, score
    return best[1], best[0]


def _ncc(strip: np.ndarray, templ: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """The zero-mean normalised cross-correlation of ``templ`` (``(h, w)`` or ``(h, w, 3)``; its ``mask``
    ``(h, w)`` float32 weighs its pixels) at each shift along ``strip`` (``h`` rows, as many channels):
    ``(strip width − w + 1,)``, −1 where it is undefined (a flat stretch)."""
    r = cv2.matchTemplate(strip, templ, cv2.TM_CCOEFF_NORMED, mask=mask)[0]
    return np.nan_to_num(r, nan=-1.0, posinf=-1.0, neginf=-1.0)


def _search(
    strip: np.ndarray, templ: np.ndarray, mask: np.ndarray | None, min_score: float
) -> tuple[float | None, float, bool]:
    """The shift px (sub-pixel) of ``templ`` along ``strip`` (float32, as :func:`_ncc` takes them) where
    it fits uniquely (:func:`_unique_peak`), None where it fits nowhere or in two places alike; the
    correlation there (the best one found, where none is taken); and whether the best fit lay at shift 0,
    the strip's start (refused as the range's end: the true peak may lie beyond it).

    Coarse to fine: the search runs on both halved in each direction (a quarter of the pixels at half
    the shifts, an eighth of the work), and at full size only within ``COARSE_REFINE_PX`` of the coarse
    peak; the score and the sub-pixel peak are then the full size's. Windows or ranges too small to
    halve (``COARSE_MIN_PX``) are searched at full size, and so is every shift where the coarse peak
    scores ``min_score`` at its range's end (the full size's may lie a shift or two within it) or the
    full size's lies at the end of the shifts it compared (the peak may lie beyond them)."""
    height, width = templ.shape[:2]
    shifts = strip.shape[1] - width + 1

    def full() -> tuple[float | None, float, bool]:
        r = _ncc(strip, templ, mask)
        k = _unique_peak(r, min_score)
        return (None if k is None else k + _peak_subpixel(r, k)), float(r.max()), int(np.argmax(r)) == 0

    if min(height, width) < COARSE_MIN_PX or shifts < COARSE_MIN_PX:
        return full()

    def halved(a: np.ndarray) -> np.ndarray:  # 2 × 2 means, an odd last row or column dropped
        h, w = a.shape[0] // 2, a.shape[1] // 2
        return cv2.resize(a[: 2 * h, : 2 * w], (w, h), interpolation=cv2.INTER_AREA)

    r_coarse = _ncc(halved(strip), halved(templ), None if mask is None else halved(mask))
    k_coarse = _unique_peak(r_coarse, min_score)
    if k_coarse is None:
        best = int(np.argmax(r_coarse))
        if best in (0, len(r_coarse) - 1) and r_coarse[best] >= min_score:
            return full()
        return None, float(r_coarse[best]), best == 0
    # coarse shift j is the full size's 2j (both halve from column 0)
    first = max(0, 2 * k_coarse - COARSE_REFINE_PX)
    last = min(shifts - 1, 2 * k_coarse + COARSE_REFINE_PX)
    r = _ncc(strip[:, first : last + width], templ, mask)
    j = int(np.argmax(r))
    k, score = first + j, float(r[j])
    if k == 0 or k == shifts - 1:  # as _unique_peak: the range's end is no peak
        return None, score, k == 0
    if j == 0 or j == len(r) - 1:
        return full()
    if score < min_score:
        return None, score, False
    return k + _peak_subpixel(r, j), score, False


def _match_whole(
    pair: _Pair,
    box: np.ndarray,
    mask: np.ndarray | None,
    d_range: tuple[float, float],
    min_score: float,
    *,
    cut: bool = True,
    fit_mask: np.ndarray | None = None,
    faces: bool = True,
) -> tuple[Plane | None, float]:
    """:func:`_match_one` on the whole window, over disparities ``d_range`` ``(lo, hi)`` px, or on its
    part that lands inside the right eye where the right eye's left border cuts it. The search compares
    ``mask``'s pixels, the plane is fitted on ``fit_mask``'s where given: the object's silhouette as
    drawn, where ``mask`` is grown by its rim (the rim's edge places the search; its background lies
    at another depth, half hidden from one eye, and biases a plane fitted on it). With ``faces``, the
    plane's fit weighs the window's faces (:func:`_faces`) by their area; where that fit fails, one
    that weighs them as they show is tried.

    The search runs in grey, and again in colour where grey finds no unique peak: colour tells apart
    what grey finds alike (a red and a green block on one row, a block and the board), at three times
    the cost, which most windows do not need."""
    lo, hi = d_range
    height, width = pair.shape
    x0, y0 = math.floor(box[0]), math.floor(box[1])
    x1, y1 = min(width, math.ceil(box[2])), min(height, math.ceil(box[3]))
    x0, y0 = max(0, x0), max(0, y0)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return None, 0.0
    step = max(1, math.ceil((y1 - y0) / MAX_TEMPLATE_ROWS))
    rows = slice(y0, y1, step)
    found, score, beyond = _search_columns(pair, x0, x1, rows, mask, (lo, hi), min_score)
    x_fit = x0  # the columns fitted: a cut window's are those the right eye sees
    # the disparities beyond d = x0 take the window's left edge out of the right eye; the part that
    # stays inside is searched there where the whole window found nothing within them, or its best fit
    # lay at their end (one that fits two places alike lies within them, and stays refused), or it fit
    # weakly: where its true place lies beyond, a weak peak within them may be a chance one
    if cut and x0 < math.floor(hi):
        if found is None and (score < min_score or beyond):
            found, score, x_fit = _search_cut(pair, x0, x1, rows, mask, (lo, hi), min_score, score)
        elif found is not None and score < CUT_RETRY_SCORE:
            d_cut, cut_score, cut_x = _search_cut(pair, x0, x1, rows, mask, (lo, hi), min_score, 0.0)
            if d_cut is not None and cut_score >= score + CUT_BETTER:
                found, score, x_fit = d_cut, cut_score, cut_x
    if found is None:
        return None, score
    # a cut window's plane is fitted on its columns inside the right eye and read beyond them (at the
    # box's centre or reference point), where the right eye does not see the object
    fit_on = mask if fit_mask is None else fit_mask
    labels = _faces(pair, x_fit, y0, x1, y1, fit_on) if faces else None
    plane = _refine_plane(pair, x_fit, y0, x1, y1, fit_on, found, labels)
    if plane is None and labels is not None:  # the faces weighed as they show
        plane = _refine_plane(pair, x_fit, y0, x1, y1, fit_on, found)
    if plane is None:  # the search's shift stands, as one disparity for the whole window
        plane = Plane(found, 0.0, 0.0, 0.5 * (x_fit + x1), 0.5 * (y0 + y1))
    return plane, score


def _search_cut(
    pair: _Pair,
    x0: int,
    x1: int,
    rows: slice,
    mask: np.ndarray | None,
    d_range: tuple[float, float],
    min_score: float,
    score: float,
) -> tuple[float | None, float, int]:
    """The disparity px of the window ``[x0, x1)`` beyond ``d = x0``, where the right eye's left border
    cuts it, from its columns that land inside; the score of the search that placed it (``score``, the
    whole window's, or better, where none did); the first column of those that placed it."""
    hi = d_range[1]
    # the whole window was searched up to d = x0 (:func:`_match_whole`). The right half of the window's
    # columns that land inside at the disparities searched so far (columns ≥ searched) lands inside up
    # to its own left edge: it is searched over every disparity up to there (a peak only counts beyond
    # what the larger window searched), then its right half, …; at each disparity it reaches, the half
    # holds at least half of what the right eye sees of the window
    searched, best_score = x0, score
    min_score = max(min_score, CUT_MIN_SCORE)
    placed: tuple[float, float, int] | None = None  # the best answer, its score, its first column
    while searched < math.floor(hi):
        x_cut = min(math.floor(hi), searched + (x1 - searched) // 2)
        if x1 - x_cut < CUT_MIN_PX:
            break
        found, cut_score, beyond = _search_columns(pair, x_cut, x1, rows, mask, d_range, min_score)
        best_score = max(best_score, cut_score)
        if found is None and cut_score >= min_score and not beyond:
            break  # the part fits two places alike: a narrower one fits more
        if found is not None and found <= searched - CUT_OVERLAP_PX:
            found = None  # the larger window searched there and found nothing unique
        searched = x_cut
        if found is None:
            continue
        # a narrow part fits more places: all the columns that land inside at its answer (from
        # ceil(found) + 2 on, so that the answer is no end of their range) must fit there alike; an
        # answer within 2 px of the part's own end has no more columns inside to ask
        x_wide = max(x0, math.ceil(found) + 2)
        if x_wide < x_cut:
            again, cut_score, _ = _search_columns(pair, x_wide, x1, rows, mask, d_range, min_score)
            if again is None or abs(again - found) > CUT_AGREE_PX:
                continue
            found, x_cut = again, x_wide
        # a chance fit of a wider part, which cannot reach the true place beyond its own left edge, may
        # pass that check: the narrower parts are searched too, and the best answer stands
        if placed is None or cut_score > placed[1]:
            placed = (found, cut_score, x_cut)
    return placed if placed is not None else (None, best_score, x0)


def _search_columns(
    pair: _Pair,
    x0: int,
    x1: int,
    rows: slice,
    mask: np.ndarray | None,
    d_range: tuple[float, float],
    min_score: float,
) -> tuple[float | None, float, bool]:
    """The disparity px at which the left eye's columns ``[x0, x1)`` of ``rows`` (``mask``'s pixels) fit
    the right eye uniquely, over ``d_range`` ``(lo, hi)`` where the window stays inside the right eye;
    None where nothing fits. The search's score, and whether the best fit lay at the largest disparity
    searched (:func:`_search`)."""
    lo, hi = d_range
    width = pair.shape[1]
    w = x1 - x0
    # the template's left edge x0 lands at x0 − d in the right eye; keep it inside the image
    d_hi = min(math.floor(hi), x0)
    d_lo = max(math.ceil(lo), x0 + w - width)
    if d_hi - d_lo < 2:  # not even a peak with two neighbours fits
        return None, 0.0, False
    m = None
    if mask is not None:
        m = mask[rows, x0:x1].astype(np.float32)
        if m.sum() < 9:
            return None, 0.0, False
    templ_rgb = pair.left_rgb[rows, x0:x1]
    strip_rgb = pair.right_rgb[rows, x0 - d_hi : x0 - d_lo + w]
    found, score, beyond = None, 0.0, False
    for templ, strip in ((_grey(templ_rgb), _grey(strip_rgb)), (templ_rgb, strip_rgb)):
        templ = templ.astype(np.float32)
        if templ.std() < 1e-3:  # a uniform patch matches everywhere and nowhere
            continue
        found, score, beyond = _search(strip.astype(np.float32), templ, m, min_score)
        if found is not None:
            break
    if found is None:
        return None, score, beyond
    # the shift k puts the template's left edge at column x0 − d_hi + k
    return float(d_hi - found), score, False


def match_boxes(
    left_rgb: np.ndarray,
    right_rgb: np.ndarray,
    boxes_left_px: Any,
    disparity_range_px: tuple[float, float] = (0.0, 256.0),
    *,
    masks_left: Sequence[np.ndarray | None] | None = None,
    min_score: float = MIN_SCORE,
) -> tuple[np.ndarray, np.ndarray]:
    """Disparity of each box of the left eye in the right eye of a rectified pair.

    The search slides each box along its rows, in grey and, where grey finds no single peak, in colour
    (where the whole box finds nothing, its part inside the right eye where the right eye's left border
    cuts it, or two of its quadrants that agree, place it); around its peak a
    slanted window (a disparity plane, :class:`Plane`) is fitted in colour, each of its faces (its parts
    by colour) weighed by its area, and the disparity is the plane's at the box's centre.

    Args:
        left_rgb, right_rgb: ``(H, W, 3)`` uint8, one size.
        boxes_left_px: ``(N, 4)`` ``x0, y0, x1, y1`` px in the left image, inside it.
        disparity_range_px: ``(lo, hi)`` px, ``lo < hi``: the object lies at ``x_left − d`` in the right
            eye for some ``d`` in it.
        masks_left: per box an optional ``(H, W)`` bool mask of the object; only its pixels are compared
            and fitted, as given (the background inside a box lies at another depth; detections are
            matched by :func:`match_detections`, which grows their masks for the search).
        min_score: zero-mean normalised cross-correlation below which no disparity is given.

    Returns:
        ``disparity_px`` ``(N,)`` at each box's centre (NaN where nothing scores ``min_score``, the peak
        lies at the range's end or a second place fits alike) and ``score`` ``(N,)`` (the correlation
        at the peak, −1 … 1; 0 where nothing was compared).

    Raises:
        InputError: an image is empty or not ``(H, W, 3)`` uint8, the images differ in size, a box is
            not inside the left image, or ``lo ≥ hi``.
    """
    pair = _pair(left_rgb, right_rgb)
    height, width = pair.shape
    try:
        lo, hi = (float(v) for v in disparity_range_px)
    except (TypeError, ValueError) as err:
        raise InputError(f"disparity_range_px = {disparity_range_px!r} must be two numbers (lo, hi)") from err
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise InputError(f"disparity_range_px = ({lo}, {hi}) must have lo < hi")
    if not -1.0 <= min_score <= 1.0:
        raise InputError(f"min_score = {min_score} must lie in [-1, 1]")
    boxes = _check_boxes(boxes_left_px, width, height)
    if masks_left is not None and len(masks_left) != len(boxes):
        raise InputError(f"masks_left has {len(masks_left)} masks for {len(boxes)} boxes")
    disparity = np.full(len(boxes), np.nan)
    score = np.zeros(len(boxes))
    for k, box in enumerate(boxes):
        mask = None if masks_left is None else masks_left[k]
        if mask is not None and mask.shape != (height, width):
            raise InputError(f"masks_left[{k}] is {mask.shape[::-1]} px; the images are {(width, height)} px")
        plane, score[k] = _match_one(pair, box, mask, lo, hi, min_score)
        if plane is not None:  # at the box's centre: a box's point in pairing (docs/geometry.md)
            disparity[k] = plane.at(0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3]))
    return disparity, score


# --- one-eye detections completed by matching -------------------------------------------------------


def detection_mask(
    det: Detection, height: int, width: int, rim_px: int = 0, columns: tuple[int, int] | None = None
) -> np.ndarray | None:
    """The detection's mask ``(H, W)`` bool, grown by ``rim_px``; None without one (or of another size).
    ``columns = (x0, x1)``: only those columns are decoded (the others are empty), which costs the
    crop, not the image."""
    if det.mask is None:
        return None
    if [int(v) for v in det.mask.get("size", ())] != [height, width]:
        return None
    crop, (x0, y0) = decode_rle_crop(det.mask, columns)
    m = np.zeros((height, width), bool)
    if crop.size == 0:
        return m
    if rim_px:  # grown on the crop and its rim: the whole image costs ten times as much
        crop = _dilated(np.pad(crop, rim_px), rim_px)
        x0, y0 = x0 - rim_px, y0 - rim_px
    # the crop may reach past the image by the rim
    cx0, cy0 = max(0, -x0), max(0, -y0)
    x1, y1 = min(width, x0 + crop.shape[1]), min(height, y0 + crop.shape[0])
    m[y0 + cy0 : y1, x0 + cx0 : x1] = crop[cy0 : cy0 + y1 - y0 - cy0, cx0 : cx0 + x1 - x0 - cx0]
    return m


def _dilated(crop: np.ndarray, rim_px: int) -> np.ndarray:
    """``crop`` ``(h, w)`` bool dilated by a ``(2 · rim_px + 1)``-square (as bool)."""
    kernel = np.ones((2 * rim_px + 1, 2 * rim_px + 1), np.uint8)
    return cv2.dilate(crop.astype(np.uint8), kernel) > 0


def _box_columns(det: Detection, width: int) -> tuple[int, int]:
    """The columns of ``det``'s box and ``2 · RIM_PX + 1`` beside it: all that matching reads of its mask
    (a window reaches ``RIM_PX`` beyond the box, and growing by ``RIM_PX`` reads as far again)."""
    margin = 2 * RIM_PX + 1
    return max(0, math.floor(det.box[0]) - margin), min(width, math.ceil(det.box[2]) + margin)


def _grown(
    mask: np.ndarray | None, rim_px: int = RIM_PX, columns: tuple[int, int] | None = None
) -> np.ndarray | None:
    """``mask`` ``(H, W)`` bool grown by ``rim_px`` (a copy), None for None; with ``columns = (x0, x1)``
    only those columns of ``mask`` are read (a speed-up): the result is exact within ``[x0 + rim_px,
    x1 − rim_px)`` and holds nothing of what lies beyond ``columns``."""
    if mask is None:
        return None
    height, width = mask.shape
    c0, c1 = columns if columns is not None else (0, width)
    m = np.zeros((height, width), bool)
    cols = np.flatnonzero(mask[:, c0:c1].any(axis=0)) + c0
    if cols.size:  # dilated on the object's crop: the whole image costs ten times as much
        rows = np.flatnonzero(mask[:, cols[0] : cols[-1] + 1].any(axis=1))
        x0, x1 = max(0, cols[0] - rim_px), min(width, cols[-1] + rim_px + 1)
        y0, y1 = max(0, rows[0] - rim_px), min(height, rows[-1] + rim_px + 1)
        m[y0:y1, x0:x1] = _dilated(mask[y0:y1, x0:x1], rim_px)
    return m


def _match_window(
    det: Detection, has_mask: bool, width: int, height: int
) -> tuple[float, float, float, float]:
    """The box to match: the whole box, or for a detection with a reference point the part of the box
    within ``TIP_WINDOW_PX`` of it (a grasper's shaft spans depths; its jaw tip is what is triangulated)."""
    x0, y0, x1, y1 = det.box
    r = RIM_PX if has_mask else 0
    x0, y0, x1, y1 = max(0.0, x0 - r), max(0.0, y0 - r), min(float(width), x1 + r), min(float(height), y1 + r)
    if det.point is None:
        return x0, y0, x1, y1
    return _around((x0, y0, x1, y1), det.point, TIP_WINDOW_PX) or (x0, y0, x1, y1)


def _onto_mask(
    det: Detection,
    window: tuple[float, float, float, float],
    mask: np.ndarray | None,
    drawn: np.ndarray | None,
    width: int,
    height: int,
) -> tuple[float, float, float, float]:
    """``window`` (:func:`_match_window`'s, around ``det``'s reference point), or where ``mask`` ``(H, W)``
    bool (the search's, grown by its rim) covers under ``TIP_MIN_MASK_SHARE`` of it, the square of the
    box around the pixel of ``drawn`` (the mask as drawn) nearest the point. The model's jaw tip and its
    mask come from two branches, and the tip can lie off the mask (beyond the jaw's end, at the box's
    corner): a window there compares little or nothing of the tool, and is refused."""
    if det.point is None or mask is None or drawn is None:
        return window
    x0, y0, x1, y1 = (int(v) for v in window)
    if mask[y0:y1, x0:x1].sum() >= TIP_MIN_MASK_SHARE * max(1, (x1 - x0) * (y1 - y0)):
        return window
    bx0, by0, bx1, by1 = _match_window(replace(det, point=None), True, width, height)
    c0, r0 = max(0, math.floor(bx0)), max(0, math.floor(by0))
    ys, xs = np.nonzero(drawn[r0 : math.ceil(by1), c0 : math.ceil(bx1)])
    if not xs.size:
        return window
    j = int(np.argmin((xs + c0 - det.point[0]) ** 2 + (ys + r0 - det.point[1]) ** 2))
    return _around((bx0, by0, bx1, by1), (float(xs[j] + c0), float(ys[j] + r0)), TIP_WINDOW_PX) or window


def _around(
    bounds: Sequence[float], point: tuple[float, float], half_px: float
) -> tuple[float, float, float, float] | None:
    """The part of ``bounds`` within ``half_px`` of ``point`` (a square), None where under 8 px a side."""
    x0, y0, x1, y1 = bounds
    px, py = point
    bx0, by0 = max(x0, px - half_px), max(y0, py - half_px)
    bx1, by1 = min(x1, px + half_px), min(y1, py + half_px)
    return (bx0, by0, bx1, by1) if bx1 - bx0 >= 8 and by1 - by0 >= 8 else None


def shifted_detection(
    det: Detection, disparity_px: float, score: float, width: int, mask: np.ndarray | None = None
) -> Detection:
    """``det`` moved by ``−disparity_px`` along x (the other eye's view of it, left → right for a positive
    disparity); the score is the detection's times the match's; no mask.

    The box is ``det``'s moved likewise and clipped to the image. Where that clips it (a part of the
    object leaves the image by the near side), its rows are those of ``det``'s ``mask`` ``(H, W)`` bool
    (not grown) that stay inside: a grasper's shaft leaving the view takes its rows with it. A detection
    with a reference point (a tool: its shaft runs on out of the image) whose box reaches the image's far
    side (x = ``width``) reaches it in the other eye too, which sees ``disparity_px`` more of it there."""
    x0, y0, x1, y1 = det.box
    box = (max(0.0, x0 - disparity_px), y0, min(float(width), x1 - disparity_px), y1)
    cut = x0 - disparity_px < 0.0 or x1 - disparity_px > width
    if cut and mask is not None and mask.shape[1] == width:
        bx0, by0 = max(0, math.floor(x0)), max(0, math.floor(y0))
        crop = mask[by0 : math.ceil(y1), bx0 : math.ceil(x1)]
        cols = np.arange(bx0, bx0 + crop.shape[1])
        inside = (cols - disparity_px >= 0.0) & (cols - disparity_px < width)
        rows = np.flatnonzero(crop[:, inside].any(axis=1))
        if rows.size:
            box = (box[0], float(rows[0] + by0), box[2], float(rows[-1] + by0 + 1))
    if det.point is not None and x1 >= width - 1.0 and disparity_px > 0:  # as Detection.touches_border
        box = (box[0], box[1], float(width), box[3])
    point = None if det.point is None else (det.point[0] - disparity_px, det.point[1])
    return replace(det, box=box, point=point, score=det.score * max(0.0, score), mask=None)


def _flip_detection(det: Detection, width: int) -> Detection:
    """``det`` seen in the mirrored image (x → width − x); its mask is dropped (flipped separately)."""
    x0, y0, x1, y1 = det.box
    point = None if det.point is None else (width - det.point[0], det.point[1])
    return replace(det, box=(width - x1, y0, width - x0, y1), point=point, mask=None)


def _hinted(det: Detection, hints: Sequence[DisparityHint]) -> float | None:
    """The disparity of the hint of ``det``'s class whose box overlaps ``det``'s most (at least
    ``HINT_MIN_IOU``), or None."""
    best, best_iou = None, HINT_MIN_IOU
    for h in hints:
        if h.label != det.label or not math.isfinite(h.disparity_px):
            continue
        a, b = det.box, h.box_left
        iw = min(a[2], b[2]) - max(a[0], b[0])
        ih = min(a[3], b[3]) - max(a[1], b[1])
        if iw <= 0 or ih <= 0:
            continue
        inter = iw * ih
        iou = inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)
        if iou >= best_iou:
            best, best_iou = h.disparity_px, iou
    return best


def _in_context(
    pair: _Pair,
    point: tuple[float, float],
    window: np.ndarray,
    mask: np.ndarray | None,
    d_range: tuple[float, float],
    min_score: float,
    fit_mask: np.ndarray | None = None,
) -> tuple[Plane | None, float]:
    """The plane of a reference point's ``window`` (``(4,)`` ``x0, y0, x1, y1`` px, the part of its box
    around ``point`` ``(x, y)`` px; its ``mask`` ``(H, W)`` bool, and ``fit_mask`` as
    :func:`_match_whole` takes them) where its search over ``d_range`` did
    not place it, placed by its context: the square of half side ``TIP_WINDOW_PX`` around ``point``,
    unmasked and not cut to the box, is matched, and where it scores at least ``CONTEXT_MIN_SCORE``,
    ``window`` is searched again within ``± max(HINT_MARGIN_PX, HINT_MARGIN_SHARE · d)`` of the square's
    disparity ``d`` at the point. Returns that search's plane and score; None and 0 where the context
    does not place it, and for a point outside the image or a window not cut around it (the whole box,
    where the point lies far from it: the square would tell nothing of the window).

    A jaw-tip window cut to its box and masked to the tool shows the jaw and the shaft behind it: along
    a shaft that lies along the rows it fits several places alike. What lies beyond the jaw's end (the
    board, another object) tells them apart; its disparity is not the jaw's, so it only narrows the
    search, and the masked window gives the answer."""
    height, width = pair.shape
    px, py = point
    if not (0.0 <= px < width and 0.0 <= py < height):
        return None, 0.0
    x0, y0, x1, y1 = (float(v) for v in window)
    if min(x0 - px, y0 - py, px - x1, py - y1) < -TIP_WINDOW_PX - 0.5:  # beyond the square: the whole box
        return None, 0.0
    square = _around((0.0, 0.0, float(width), float(height)), point, TIP_WINDOW_PX)
    if square is None:
        return None, 0.0
    context, score = _match_whole(pair, np.array(square), None, d_range, min_score, faces=False)
    if context is None or score < CONTEXT_MIN_SCORE:
        return None, 0.0
    return _match_near(pair, window, mask, context.at(px, py), d_range, min_score, fit_mask)


def _match_near(
    pair: _Pair,
    window: np.ndarray,
    mask: np.ndarray | None,
    d_px: float,
    d_range: tuple[float, float],
    min_score: float,
    fit_mask: np.ndarray | None = None,
) -> tuple[Plane | None, float]:
    """:func:`_match_one` of ``window`` within ``± max(HINT_MARGIN_PX, HINT_MARGIN_SHARE · d_px)`` of
    ``d_px``, inside ``d_range``: a short search has fewer places that fit alike. None and 0 where that
    leaves under 3 px."""
    margin = max(HINT_MARGIN_PX, HINT_MARGIN_SHARE * abs(d_px))
    lo, hi = max(d_range[0], d_px - margin), min(d_range[1], d_px + margin)
    if hi - lo < 3:
        return None, 0.0
    return _match_one(pair, window, mask, lo, hi, min_score, fit_mask)


class Matches(NamedTuple):
    """What :func:`match_detections` finds for ``N`` detections: ``disparity_px`` ``(N,)`` at
    ``at_px`` ``(N, 2)`` (the detection's reference point, else its box's centre; NaN where unmatched),
    the search's ``score`` ``(N,)``, the ``windows_px`` ``(N, 4)`` compared, and the plane's ``slopes``
    ``(N, 2)`` px per px: ``d(x, y) = disparity + slope_x · (x − at_x) + slope_y · (y − at_y)`` over
    the window."""

    disparity_px: np.ndarray
    score: np.ndarray
    windows_px: np.ndarray
    at_px: np.ndarray
    slopes: np.ndarray


def match_detections(
    dets: Sequence[Detection],
    masks: Sequence[np.ndarray | None],
    src_rgb: np.ndarray,
    dst_rgb: np.ndarray,
    d_range: tuple[float, float],
    min_score: float = MIN_SCORE,
    hints: Sequence[DisparityHint] = (),
) -> Matches:
    """What :func:`complete_stereo` matches for each of ``dets`` (seen in ``src_rgb``; ``masks`` ``(H,
    W)`` bool as drawn, :func:`detection_mask` without a rim, or None). The window compared is the box,
    or the part of it around the reference point (moved onto the mask where the point lies off it,
    :func:`_onto_mask`); the search compares its mask grown by ``RIM_PX`` (the
    silhouette's edge places an object whose inside is flat), the disparity plane is fitted on the mask
    as drawn (the rim's background lies farther, and a plane fitted on it read the objects too far:
    0.84 px too little disparity at 176–294 mm, docs/closed-loop.md; two agreeing quadrants' planes
    stay on the grown mask, :func:`_match_one`) and read at the reference point (a jaw's tip lies at the
    window's edge, often nearer or farther than the jaw's texture). A detection with a hint
    (:func:`_hinted`) is searched near the hint's disparity first (``± max(HINT_MARGIN_PX,
    HINT_MARGIN_SHARE · d)``, inside ``d_range``): a short search has fewer places that fit alike
    (another block of the same colour along the row); where it finds nothing, the whole range is
    searched. A reference point's window that the whole range does not place is placed by its context
    (:func:`_in_context`)."""
    pair = _pair(src_rgb, dst_rgb)
    height, width = pair.shape
    lo, hi = d_range
    n = len(dets)
    windows = np.array([_match_window(d, m is not None, width, height) for d, m in zip(dets, masks)])
    windows = windows.reshape(-1, 4)
    at = np.array(
        [
            d.point if d.point is not None else (0.5 * (d.box[0] + d.box[2]), 0.5 * (d.box[1] + d.box[3]))
            for d in dets
        ]
    ).reshape(-1, 2)
    disparity, score, slopes = np.full(n, np.nan), np.zeros(n), np.zeros((n, 2))
    for k, (det, drawn) in enumerate(zip(dets, masks)):
        mask = _grown(drawn, RIM_PX, _box_columns(det, width))
        windows[k] = _onto_mask(det, tuple(windows[k]), mask, drawn, width, height)
        hint = _hinted(det, hints) if hints else None
        plane = None
        if hint is not None:
            plane, score[k] = _match_near(pair, windows[k], mask, hint, (lo, hi), min_score, drawn)
        if plane is None:
            plane, score[k] = _match_one(pair, windows[k], mask, lo, hi, min_score, drawn)
        if plane is None and det.point is not None:
            plane, tip_score = _in_context(pair, det.point, windows[k], mask, (lo, hi), min_score, drawn)
            if plane is not None:
                score[k] = tip_score
        if plane is None:
            continue
        disparity[k] = plane.at(*at[k])
        slopes[k] = plane.slope_x, plane.slope_y
    return Matches(disparity, score, windows, at, slopes)


def _complete(
    dets: Sequence[Detection],
    own_masks: Sequence[np.ndarray | None],
    src_rgb: np.ndarray,
    dst_rgb: np.ndarray,
    d_range: tuple[float, float],
    min_score: float,
    hints: Sequence[DisparityHint] = (),
) -> list[Detection | None]:
    """Each of ``dets`` (seen in ``src_rgb``, with their masks as drawn) found in ``dst_rgb``, None where the
    match fails (:func:`match_detections`); the other eye's box keeps the drawn masks' rows
    (:func:`shifted_detection`)."""
    if not dets:
        return []
    width = src_rgb.shape[1]
    disparity, score, *_ = match_detections(dets, own_masks, src_rgb, dst_rgb, d_range, min_score, hints)
    return [
        None if np.isnan(d) else shifted_detection(det, float(d), float(s), width, own)
        for det, own, d, s in zip(dets, own_masks, disparity, score)
    ]


def complete_stereo(
    detections: StereoDetections,
    left_rgb: np.ndarray,
    right_rgb: np.ndarray,
    settings: Settings,
    *,
    mode: str = "both",
    min_score: float = MIN_SCORE,
    hints: Sequence[DisparityHint] = (),
) -> tuple[StereoDetections, int]:
    """The other eye's detection of each object seen in one eye only, found by :func:`match_boxes`.

    ``mode = "left+match"``: ``detections.right`` is ignored and every left detection is matched into
    the right eye. ``mode = "both"``: detections that :func:`~ravencam.geometry.pairing.pair_stereo`
    leaves unmatched (seen in one eye, or its partner outside the epipolar band; not those cut by the
    border, whose box centre is no physical point) are matched into the other eye (the right eye's by
    flipping both images, which turns right → left into left → right). Each eye then holds each object
    once: a match onto a box of its class that the eye holds already (IoU ≥ ``SAME_OBJECT_IOU``) is
    dropped where that box is paired (or is another match), and replaces it where it is not (the box
    leaves with its mask and score; the match, consistent with its source box, pairs), and a box so
    replaced is not matched back; the eyes' detections keep their order, the matches follow them.
    ``hints`` (the loop's tracks, :class:`DisparityHint`) narrow each match to near where its object was
    (:func:`match_detections`).

    Returns:
        the completed detections and how many matches they hold (in ``both`` mode, those that complete
        an object seen alone, or take the place of its unpaired box in the other eye).
    """
    if mode not in ("both", "left+match"):
        raise InputError(f"perception.stereo = {mode!r}; expected 'both' or 'left+match'")
    d_range = disparity_range_px(settings.camera, settings.pairing)
    width = left_rgb.shape[1]
    height = left_rgb.shape[0]
    if mode == "left+match":
        own = [detection_mask(d, height, width, columns=_box_columns(d, width)) for d in detections.left]
        found = _complete(detections.left, own, left_rgb, right_rgb, d_range, min_score, hints)
        right = tuple(d for d in found if d is not None)
        return StereoDetections(detections.left, right), len(right)

    from ravencam.geometry.pairing import pair_stereo

    left, right = detections.left, detections.right
    result = pair_stereo(left, right, settings.camera, settings.classes, settings.pairing)
    paired_left, paired_right = {p.left for p in result.pairs}, {p.right for p in result.pairs}
    lonely = [u for u in result.unmatched if u.reason != "truncated"]
    lonely_left = [u.index for u in lonely if u.eye == "left"]
    own = [detection_mask(left[i], height, width, columns=_box_columns(left[i], width)) for i in lonely_left]
    found = _complete([left[i] for i in lonely_left], own, left_rgb, right_rgb, d_range, min_score, hints)
    # a match onto a box of its class that the right eye has already (IoU ≥ SAME_OBJECT_IOU) is that
    # object: where that box is paired the object is in stereo already and the match is dropped; where
    # it is not (its rows or its cut kept pairing from seeing them as one), the match takes its place,
    # consistent with the left box by construction, and it is not matched back into the left eye
    # (the best matches first: of two boxes of one object seen alone, the better one's match stays)
    keep_right, new_right, completed_left = set(range(len(right))), [], set()
    for i, det in sorted(
        ((i, d) for i, d in zip(lonely_left, found) if d is not None), key=lambda m: -m[1].score
    ):
        same = {j for j in keep_right if _same_object(right[j], det)}
        if same & paired_right or any(_same_object(n, det) for n in new_right):
            continue
        keep_right -= same
        new_right.append(det)
        completed_left.add(i)
    lonely_right = [u.index for u in lonely if u.eye == "right" and u.index in keep_right]
    flipped = [_flip_detection(right[j], width) for j in lonely_right]
    own = [
        None if m is None else m[:, ::-1]
        for m in (
            detection_mask(right[j], height, width, columns=_box_columns(right[j], width))
            for j in lonely_right
        )
    ]
    # a hint's box seen from the right eye, mirrored as the right eye's detections are
    flipped_hints = [
        DisparityHint(h.label, (width - x1 + d, y0, width - x0 + d, y1), d)
        for h in hints
        for (x0, y0, x1, y1), d in [(h.box_left, h.disparity_px)]
    ]
    found = _complete(flipped, own, right_rgb[:, ::-1], left_rgb[:, ::-1], d_range, min_score, flipped_hints)
    keep_left, new_left = set(range(len(left))), []
    for det in sorted((_flip_detection(d, width) for d in found if d is not None), key=lambda d: -d.score):
        same = {i for i in keep_left if _same_object(left[i], det)}
        if same & (paired_left | completed_left) or any(_same_object(n, det) for n in new_left):
            continue
        keep_left -= same
        new_left.append(det)
    out = StereoDetections(
        tuple(left[i] for i in sorted(keep_left)) + tuple(new_left),
        tuple(right[j] for j in sorted(keep_right)) + tuple(new_right),
    )
    return out, len(new_left) + len(new_right)


def _same_object(a: Detection, b: Detection) -> bool:
    """Two detections of one eye are one object: one class, boxes overlapping by ``SAME_OBJECT_IOU``."""
    from ravencam.perception.metrics import box_iou

    return (
        a.label == b.label and float(box_iou(np.array([a.box]), np.array([b.box]))[0, 0]) >= SAME_OBJECT_IOU
    )
