"""Stereo pairing: which left-eye detection is the same object as which right-eye detection.

Two strategies. ``paper``: sort each eye by x, pair in order, drop pairs whose classes differ or whose
rows differ by more than the tolerance (the paper's code). ``optimal``: a minimum-cost assignment over
epipolar-consistent candidates (same class group, rows within tolerance, disparity positive and within
the range the working distances imply). Every detection left unpaired is returned with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from ravencam.config.camera import StereoCamera
from ravencam.config.classes import ClassList
from ravencam.config.rules import PairingConfig
from ravencam.geometry.detections import Detection, reference_points

__all__ = ["Pair", "Unmatched", "PairingResult", "pair_stereo", "UNMATCHED_REASONS"]

UNMATCHED_REASONS = (
    "truncated",  # the box touches the image border and carries no point
    "no_candidate",  # nothing in the other eye is epipolar-consistent with it
    "not_assigned",  # it had candidates, but each went to a better partner
    "class_mismatch",  # paper: its in-order partner has another class
    "row_mismatch",  # paper: its in-order partner lies on a row too far away
    "no_partner",  # paper: the other eye has fewer detections
)

# Cost of pairing two labels of the same group that differ (e.g. left/right grasper swapped in one
# eye): allowed, but any same-label candidate within tolerance wins over it.
_LABEL_MISMATCH_COST = 1.0


@dataclass(frozen=True)
class Pair:
    """Left detection ``left`` (index into the left list) is the same object as right ``right``.

    ``label`` is the pair's class: the common label, or the higher-scoring one's when they differ.
    ``left_px`` and ``right_px`` are the reference points, ``(2,)`` px each.
    """

    left: int
    right: int
    label: str
    left_px: tuple[float, float]
    right_px: tuple[float, float]


@dataclass(frozen=True)
class Unmatched:
    """A detection left unpaired, and why (one of :data:`UNMATCHED_REASONS`)."""

    eye: Literal["left", "right"]
    index: int
    label: str
    reason: str


@dataclass(frozen=True)
class PairingResult:
    pairs: tuple[Pair, ...]
    unmatched: tuple[Unmatched, ...]

    def pixel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference points of the pairs: left ``(P, 2)`` px and right ``(P, 2)`` px."""
        left = np.array([p.left_px for p in self.pairs], dtype=np.float64).reshape(-1, 2)
        right = np.array([p.right_px for p in self.pairs], dtype=np.float64).reshape(-1, 2)
        return left, right


def pair_stereo(
    left: Sequence[Detection],
    right: Sequence[Detection],
    camera: StereoCamera,
    classes: ClassList,
    config: PairingConfig = PairingConfig(),
) -> PairingResult:
    """Pair the detections of a rectified stereo pair (see the module doc for the strategies).

    Labels must be known to ``classes`` (ids or display names); the caller validates them.
    """
    left_pts, left_cut = reference_points(left, camera.width, camera.height)
    right_pts, right_cut = reference_points(right, camera.width, camera.height)
    if config.use_truncated:
        left_cut = np.zeros_like(left_cut)
        right_cut = np.zeros_like(right_cut)
    unmatched = [Unmatched("left", i, left[i].label, "truncated") for i in np.flatnonzero(left_cut)]
    unmatched += [Unmatched("right", j, right[j].label, "truncated") for j in np.flatnonzero(right_cut)]
    li = [int(i) for i in np.flatnonzero(~left_cut)]
    ri = [int(j) for j in np.flatnonzero(~right_cut)]
    if config.strategy == "paper":
        pairs, rest = _pair_in_order(left, right, left_pts, right_pts, li, ri, classes, config)
    else:
        pairs, rest = _pair_optimal(left, right, left_pts, right_pts, li, ri, camera, classes, config)
    unmatched += rest
    pairs.sort(key=lambda p: (p.left, p.right))
    unmatched.sort(key=lambda u: (u.eye, u.index))
    return PairingResult(tuple(pairs), tuple(unmatched))


def _canonical(dets: Sequence[Detection], pts: np.ndarray, idx: list[int]) -> list[int]:
    """Indices in an order that depends only on the detections' content, not their input order."""
    return sorted(idx, key=lambda i: (pts[i, 0], pts[i, 1], dets[i].label, -dets[i].score, dets[i].box))


def _make_pair(left, right, left_pts, right_pts, i: int, j: int) -> Pair:
    a, b = left[i], right[j]
    label = a.label if (a.label == b.label or a.score >= b.score) else b.label
    return Pair(i, j, label, tuple(left_pts[i].tolist()), tuple(right_pts[j].tolist()))


def _pair_in_order(left, right, left_pts, right_pts, li, ri, classes, config):
    lo, ro = _canonical(left, left_pts, li), _canonical(right, right_pts, ri)
    pairs: list[Pair] = []
    unmatched: list[Unmatched] = []
    for i, j in zip(lo, ro):
        if classes.lookup(left[i].label) != classes.lookup(right[j].label):
            reason = "class_mismatch"
        elif abs(left_pts[i, 1] - right_pts[j, 1]) > config.vertical_tolerance_px:
            reason = "row_mismatch"
        else:
            pairs.append(_make_pair(left, right, left_pts, right_pts, i, j))
            continue
        unmatched += [Unmatched("left", i, left[i].label, reason), Unmatched("right", j, right[j].label, reason)]
    n = min(len(lo), len(ro))
    unmatched += [Unmatched("left", i, left[i].label, "no_partner") for i in lo[n:]]
    unmatched += [Unmatched("right", j, right[j].label, "no_partner") for j in ro[n:]]
    return pairs, unmatched


def _pair_optimal(left, right, left_pts, right_pts, li, ri, camera, classes, config):
    lo, ro = _canonical(left, left_pts, li), _canonical(right, right_pts, ri)
    pairs: list[Pair] = []
    if not lo or not ro:
        return pairs, [Unmatched("left", i, left[i].label, "no_candidate") for i in lo] + [
            Unmatched("right", j, right[j].label, "no_candidate") for j in ro
        ]
    lp, rp = left_pts[lo], right_pts[ro]
    l_lab = [classes.lookup(left[i].label) for i in lo]
    r_lab = [classes.lookup(right[j].label) for j in ro]
    l_grp = np.array([classes.group_of(x) for x in l_lab])
    r_grp = np.array([classes.group_of(x) for x in r_lab])
    dy = np.abs(lp[:, None, 1] - rp[None, :, 1])
    disparity = lp[:, None, 0] - rp[None, :, 0]
    f_s = camera.fx * camera.baseline_mm
    feasible = (
        (l_grp[:, None] == r_grp[None, :])
        & (dy <= config.vertical_tolerance_px)
        & (disparity >= f_s / config.max_depth_mm)
        & (disparity <= f_s / config.min_depth_mm)
    )
    same = np.array(l_lab)[:, None] == np.array(r_lab)[None, :]
    cost = dy / config.vertical_tolerance_px + np.where(same, 0.0, _LABEL_MISMATCH_COST)
    big = 1e6  # infeasible entries: a finite cost keeps the solver defined, then they are discarded
    rows, cols = linear_sum_assignment(np.where(feasible, cost, big))
    taken_l, taken_r = set(), set()
    for r, c in zip(rows, cols):
        if feasible[r, c]:
            pairs.append(_make_pair(left, right, left_pts, right_pts, lo[r], ro[c]))
            taken_l.add(r)
            taken_r.add(c)
    unmatched = [
        Unmatched("left", lo[r], left[lo[r]].label, "not_assigned" if feasible[r].any() else "no_candidate")
        for r in range(len(lo))
        if r not in taken_l
    ]
    unmatched += [
        Unmatched("right", ro[c], right[ro[c]].label, "not_assigned" if feasible[:, c].any() else "no_candidate")
        for c in range(len(ro))
        if c not in taken_r
    ]
    return pairs, unmatched
