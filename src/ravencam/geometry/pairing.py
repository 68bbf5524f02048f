"""Stereo pairing: which left-eye detection is the same object as which right-eye detection.

Two strategies. ``paper``: sort each eye by x, pair in order, drop pairs whose classes differ or whose
rows differ by more than the tolerance (the paper's code). ``optimal``: a minimum-cost assignment over
epipolar-consistent candidates (same class group, rows within tolerance, disparity positive and within
the range the working distances imply). Every detection left unpaired is returned with its reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.optimize import linear_sum_assignment

from ravencam.config.camera import StereoCamera
from ravencam.config.classes import ClassList
from ravencam.config.rules import PairingConfig
from ravencam.errors import InputError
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

_NO_POINT = (np.nan, np.nan)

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
    _arrays: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False, compare=False)

    def pixel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference points of the pairs: left ``(P, 2)`` px and right ``(P, 2)`` px (read-only)."""
        if self._arrays is not None:
            return self._arrays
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

    Raises:
        InputError: an eye has more than ``config.max_detections_per_eye`` detections.
    """
    for name, dets in (("left", left), ("right", right)):
        if len(dets) > config.max_detections_per_eye:
            raise InputError(
                f"the {name} eye has {len(dets)} detections, more than pairing.max_detections_per_eye = "
                f"{config.max_detections_per_eye} allows (pairing time grows with their square); "
                "raise the setting to pair them"
            )
    table = classes.table()
    codes = classes.codes()
    eyes = _Eye.both(left, right, codes, camera, config)
    unmatched = [
        Unmatched(name, int(i), dets[i].label, "truncated")
        for name, eye, dets in (("left", eyes[0], left), ("right", eyes[1], right))
        if eye.truncated.any()
        for i in np.flatnonzero(eye.truncated)
    ]
    lo, ro = _canonical(eyes[0], eyes[1])
    if config.strategy == "paper":
        found, rest = _pair_in_order(eyes[0], eyes[1], lo, ro, config)
    else:
        found, rest = _pair_optimal(eyes[0], eyes[1], lo, ro, camera, config)
    found.sort()
    left_xy, right_xy = eyes[0].points.tolist(), eyes[1].points.tolist()
    pairs = []
    for i, j in found:
        a, b = left[i], right[j]
        label = a.label if (a.label == b.label or a.score >= b.score) else b.label
        pairs.append(Pair(i, j, table[label].id, tuple(left_xy[i]), tuple(right_xy[j])))
    if rest:
        unmatched += [
            Unmatched(eye, i, (left if eye == "left" else right)[i].label, why) for eye, i, why in rest
        ]
        unmatched.sort(key=lambda u: (u.eye, u.index))
    arrays = (
        eyes[0].points[[i for i, _ in found]].reshape(-1, 2),
        eyes[1].points[[j for _, j in found]].reshape(-1, 2),
    )
    for a in arrays:
        a.flags.writeable = False  # the result is frozen; so are its arrays
    return PairingResult(tuple(pairs), tuple(unmatched), arrays)


@dataclass(frozen=True)
class _Eye:
    """One eye's detections as arrays: reference points ``(N, 2)``, label and group codes, scores, boxes."""

    points: np.ndarray
    truncated: np.ndarray
    label: np.ndarray
    group: np.ndarray
    score: np.ndarray
    boxes: np.ndarray

    @classmethod
    def both(
        cls,
        left: Sequence[Detection],
        right: Sequence[Detection],
        codes: dict,
        camera: StereoCamera,
        config: PairingConfig,
    ) -> tuple[_Eye, _Eye]:
        """Both eyes from one array of (box, score, class code, group code, point or NaN) per detection:
        a handful of numpy calls per frame, whatever the number of detections."""
        rows = np.array(
            [
                (*d.box, d.score, *codes[d.label], *(d.point if d.point is not None else _NO_POINT))
                for dets in (left, right)
                for d in dets
            ],
            dtype=np.float64,
        ).reshape(-1, 9)
        points, truncated = reference_points(
            (), camera.width, camera.height, boxes=rows[:, :4], points=rows[:, 7:]
        )
        if config.use_truncated:
            truncated = np.zeros_like(truncated)
        n = len(left)
        return tuple(
            cls(points[sl], truncated[sl], rows[sl, 5], rows[sl, 6], rows[sl, 4], rows[sl, :4])
            for sl in (slice(0, n), slice(n, None))
        )

    def canonical(self) -> np.ndarray:
        """Indices of the usable detections in an order set by their content alone, never by input order:
        x, then y, label, higher score, box (np.lexsort's last key is the primary one)."""
        idx = np.flatnonzero(~self.truncated) if self.truncated.any() else np.arange(len(self.truncated))
        pts = self.points[idx]
        order = np.lexsort((pts[:, 1], pts[:, 0]))
        xy = pts[order]
        if len(xy) > 1 and np.any(
            (xy[1:] == xy[:-1]).all(axis=1)
        ):  # same point twice: break the tie by content
            keys = np.concatenate(
                [self.boxes[idx, ::-1], -self.score[idx, None], self.label[idx, None], pts[:, ::-1]], axis=1
            )
            order = np.lexsort(keys.T)
        return idx[order]


def _canonical(le: _Eye, re: _Eye) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`_Eye.canonical` of both eyes with one sort: eye first, then x, then y."""
    n_l, n_r = len(le.points), len(re.points)
    if (le.truncated.any() or re.truncated.any()) or n_l < 2 or n_r < 2:
        return le.canonical(), re.canonical()
    pts = np.concatenate([le.points, re.points])
    eye = np.repeat((0, 1), (n_l, n_r))
    order = np.lexsort((pts[:, 1], pts[:, 0], eye))
    xy = pts[order]
    same = (xy[1:] == xy[:-1]).all(axis=1) & (eye[order][1:] == eye[order][:-1])
    if same.any():  # a point twice in one eye: break the tie by content
        return le.canonical(), re.canonical()
    return order[:n_l], order[n_l:] - n_l


def _pair_in_order(le: _Eye, re: _Eye, lo: np.ndarray, ro: np.ndarray, config: PairingConfig):
    found: list[tuple[int, int]] = []
    rest: list[tuple[str, int, str]] = []
    for i, j in zip(lo.tolist(), ro.tolist()):
        if le.label[i] != re.label[j]:
            reason = "class_mismatch"
        elif abs(le.points[i, 1] - re.points[j, 1]) > config.vertical_tolerance_px:
            reason = "row_mismatch"
        else:
            found.append((i, j))
            continue
        rest += [("left", i, reason), ("right", j, reason)]
    n = min(len(lo), len(ro))
    rest += [("left", i, "no_partner") for i in lo[n:].tolist()]
    rest += [("right", j, "no_partner") for j in ro[n:].tolist()]
    return found, rest


def _pair_optimal(
    le: _Eye,
    re: _Eye,
    lo: np.ndarray,
    ro: np.ndarray,
    camera: StereoCamera,
    config: PairingConfig,
    dense_max: int | None = None,
):
    if len(lo) == 0 or len(ro) == 0:
        return [], [("left", i, "no_candidate") for i in lo.tolist()] + [
            ("right", j, "no_candidate") for j in ro.tolist()
        ]
    if len(lo) * len(ro) > (_DENSE_MAX if dense_max is None else dense_max):
        return _pair_sparse(le, re, lo, ro, camera, config)
    lp, rp = le.points[lo], re.points[ro]
    dy = np.abs(lp[:, 1, None] - rp[None, :, 1])
    disparity = lp[:, 0, None] - rp[None, :, 0]
    f_s = camera.fx * camera.baseline_mm
    feasible = (le.group[lo, None] == re.group[None, ro]) & (dy <= config.vertical_tolerance_px)
    feasible &= (disparity >= f_s / config.max_depth_mm) & (disparity <= f_s / config.min_depth_mm)
    cost = dy * (1.0 / config.vertical_tolerance_px)
    cost += _LABEL_MISMATCH_COST * (le.label[lo, None] != re.label[None, ro])
    # Infeasible entries get a cost larger than any feasible assignment's total, so the solver first
    # maximises the number of feasible pairs; those it still picks are discarded below.
    cost[~feasible] = 1e6
    rows, cols = linear_sum_assignment(cost)
    keep = feasible[rows, cols]
    rows, cols = rows[keep].tolist(), cols[keep].tolist()
    lo_list, ro_list = lo.tolist(), ro.tolist()
    found = [(lo_list[r], ro_list[c]) for r, c in zip(rows, cols)]
    rest: list[tuple[str, int, str]] = []
    if len(rows) < len(lo_list):
        any_l, taken = feasible.any(axis=1), set(rows)
        rest += [
            ("left", lo_list[r], "not_assigned" if any_l[r] else "no_candidate")
            for r in range(len(lo_list))
            if r not in taken
        ]
    if len(cols) < len(ro_list):
        any_r, taken = feasible.any(axis=0), set(cols)
        rest += [
            ("right", ro_list[c], "not_assigned" if any_r[c] else "no_candidate")
            for c in range(len(ro_list))
            if c not in taken
        ]
    return found, rest


# Up to this many left × right entries the cost matrix is dense (a frame's handful of detections: fastest);
# beyond, only the epipolar-consistent candidates are kept, and memory grows with their number alone.
_DENSE_MAX = 250_000
_CHUNK_CANDIDATES = 1 << 18  # candidates of the row band examined at once (bounds the scratch memory)
_SPARSE_COST_STEPS = 10_000  # the sparse solver's cost resolution: 1e-4 of the row tolerance


def _candidates(
    le: _Eye, re: _Eye, lo: np.ndarray, ro: np.ndarray, camera: StereoCamera, config: PairingConfig
):
    """The epipolar-consistent pairs, as :func:`_pair_optimal`'s dense ``feasible`` holds them, without an
    N×M matrix: the right points sorted by row, each left point's row band found by bisection, the bands
    examined a chunk at a time. Returns left and right positions in ``lo``/``ro`` and the row differences,
    ``(K,)`` each."""
    lp, rp = le.points[lo], re.points[ro]
    tol = config.vertical_tolerance_px
    f_s = camera.fx * camera.baseline_mm
    d_min, d_max = f_s / config.max_depth_mm, f_s / config.min_depth_mm
    by_row = np.argsort(rp[:, 1], kind="stable")
    rows_sorted = rp[by_row, 1]
    slack = 1e-9 * (1.0 + tol + np.abs(lp[:, 1]))  # the band a little wide: the exact test follows
    start = np.searchsorted(rows_sorted, lp[:, 1] - tol - slack, side="left")
    count = np.searchsorted(rows_sorted, lp[:, 1] + tol + slack, side="right") - start
    ends = np.cumsum(count)
    out_l, out_r, out_dy = [], [], []
    first = 0
    while first < len(lp):
        base = ends[first - 1] if first else 0
        last = int(np.searchsorted(ends, base + _CHUNK_CANDIDATES, side="right"))
        last = max(last, first + 1)  # one left point's band is at most len(rp)
        n = count[first:last]
        li = np.repeat(np.arange(first, last), n)
        offset = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        ri = by_row[np.repeat(start[first:last], n) + offset]
        dy = np.abs(lp[li, 1] - rp[ri, 1])
        disparity = lp[li, 0] - rp[ri, 0]
        ok = (dy <= tol) & (disparity >= d_min) & (disparity <= d_max)
        ok &= le.group[lo[li]] == re.group[ro[ri]]
        out_l.append(li[ok].astype(np.int32))  # at most max_detections_per_eye: int32 halves the memory
        out_r.append(ri[ok].astype(np.int32))
        out_dy.append(dy[ok])
        first = last
    return np.concatenate(out_l), np.concatenate(out_r), np.concatenate(out_dy)


def _pair_sparse(
    le: _Eye, re: _Eye, lo: np.ndarray, ro: np.ndarray, camera: StereoCamera, config: PairingConfig
):
    """:func:`_pair_optimal` for many detections: the same objective (most pairs, then least cost) on a
    sparse graph of the candidates, memory linear in their number.

    Every detection may stay unpaired at a cost ``u`` larger than any assignment's total, through a
    dummy partner of its own; the dummies pair with each other along the candidate edges at no extra
    cost, so a full matching always exists (the usual square augmentation of a rectangular assignment).
    Edge weights are shifted by 1: the sparse solver reads a zero as no edge.
    """
    from scipy.sparse import csr_array
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    li, ri, dy = _candidates(le, re, lo, ro, camera, config)
    n, m, k = len(lo), len(ro), len(li)
    lo_list, ro_list = lo.tolist(), ro.tolist()
    if k == 0:
        return [], [("left", i, "no_candidate") for i in lo_list] + [
            ("right", j, "no_candidate") for j in ro_list
        ]
    cost = dy * (1.0 / config.vertical_tolerance_px)
    cost += _LABEL_MISMATCH_COST * (le.label[lo[li]] != re.label[ro[ri]])
    # Whole numbers: the solver loops forever on some float costs (exact sums of integers avoid it).
    weights_real = np.rint(cost * _SPARSE_COST_STEPS) + 1.0
    del cost, dy
    unpaired = 2.0 * float(weights_real.max() + 1.0) * (min(n, m) + 1)  # above any assignment's total
    i32 = np.int32
    rows = np.concatenate([li, np.arange(n, dtype=i32), n + np.arange(m, dtype=i32), n + ri])
    cols = np.concatenate([ri, m + np.arange(n, dtype=i32), np.arange(m, dtype=i32), m + li])
    weights = np.concatenate([weights_real, np.full(n + m, unpaired), np.ones(k)])
    del weights_real
    graph = csr_array((weights, (rows, cols)), shape=(n + m, m + n))
    del rows, cols, weights
    got_rows, got_cols = min_weight_full_bipartite_matching(graph)
    real = (got_rows < n) & (got_cols < m)
    rows_l, cols_r = got_rows[real].tolist(), got_cols[real].tolist()
    found = [(lo_list[r], ro_list[c]) for r, c in zip(rows_l, cols_r)]
    any_l = np.zeros(n, dtype=bool)
    any_r = np.zeros(m, dtype=bool)
    any_l[li] = True
    any_r[ri] = True
    taken_l, taken_r = set(rows_l), set(cols_r)
    rest = [
        ("left", lo_list[r], "not_assigned" if any_l[r] else "no_candidate")
        for r in range(n)
        if r not in taken_l
    ]
    rest += [
        ("right", ro_list[c], "not_assigned" if any_r[c] else "no_candidate")
        for c in range(m)
        if c not in taken_r
    ]
    return found, rest
