"""Detection metrics: the paper's accuracy and centre errors, the class confusion matrix, COCO mAP.

The paper counts a true object as found when its centre lies inside a predicted box of its class; one
prediction finds at most one object. Which object each prediction takes is chosen by a maximum bipartite
matching, so the count does not depend on the order of the predictions.
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ravencam.config import GROUPS, ClassList
from ravencam.geometry.detections import Detection

__all__ = [
    "GroundTruth",
    "PerceptionReport",
    "box_iou",
    "centre_matches",
    "coco_map",
    "confusion_pairs",
]


@dataclass(frozen=True)
class GroundTruth:
    """The true objects of one image: ``labels`` (N,) class ids, ``boxes`` (N, 4) px, ``points`` (N, 2)
    px (NaN where none); for mask mAP either ``masks`` (N, H, W) uint8 or ``rles`` (N COCO RLEs, the
    compact form for whole datasets)."""

    labels: tuple[str, ...]
    boxes: np.ndarray
    points: np.ndarray
    masks: np.ndarray | None = None
    rles: tuple[dict[str, Any], ...] | None = None

    @property
    def centres(self) -> np.ndarray:
        return 0.5 * (self.boxes[:, :2] + self.boxes[:, 2:])


def _max_matching(feasible: np.ndarray) -> list[tuple[int, int]]:
    """Maximum bipartite matching of a boolean (rows, cols) matrix (Kuhn's augmenting paths)."""
    n_rows, n_cols = feasible.shape
    col_of_row = [-1] * n_rows
    row_of_col = [-1] * n_cols

    def augment(r: int, seen: list[bool]) -> bool:
        for c in np.flatnonzero(feasible[r]):
            if not seen[c]:
                seen[c] = True
                if row_of_col[c] < 0 or augment(row_of_col[c], seen):
                    row_of_col[c], col_of_row[r] = r, int(c)
                    return True
        return False

    for r in range(n_rows):
        augment(r, [False] * n_cols)
    return [(r, c) for r, c in enumerate(col_of_row) if c >= 0]


def centre_matches(
    gt_labels: Sequence[str], gt_centres: np.ndarray, pred_labels: Sequence[str], pred_boxes: np.ndarray
) -> list[tuple[int, int]]:
    """The paper's matching: pairs ``(true i, predicted j)`` with true centre ``(N, 2)`` px inside predicted
    box ``(M, 4)`` px, same class, each prediction and each object used at most once, as many as possible."""
    gt_centres = np.asarray(gt_centres, dtype=np.float64).reshape(-1, 2)
    pred_boxes = np.asarray(pred_boxes, dtype=np.float64).reshape(-1, 4)
    same = (
        np.array(gt_labels, dtype=object)[:, None] == np.array(pred_labels, dtype=object)[None, :]
        if len(gt_labels) and len(pred_labels)
        else np.zeros((len(gt_labels), len(pred_labels)), dtype=bool)
    )
    x, y = gt_centres[:, 0:1], gt_centres[:, 1:2]
    inside = (
        (x >= pred_boxes[:, 0]) & (x <= pred_boxes[:, 2]) & (y >= pred_boxes[:, 1]) & (y <= pred_boxes[:, 3])
    )
    return _max_matching(same & inside)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU ``(N, M)`` of boxes ``(N, 4)`` and ``(M, 4)`` px."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def confusion_pairs(
    gt_boxes: np.ndarray, pred_boxes: np.ndarray, pred_scores: np.ndarray, iou_thresh: float = 0.5
) -> tuple[list[tuple[int, int]], list[int], list[int]]:
    """Class-agnostic greedy matching by IoU (highest score first), for the confusion matrix.

    Returns matched ``(true i, predicted j)`` pairs, unmatched true objects, unmatched predictions.
    """
    iou = box_iou(gt_boxes, pred_boxes)
    free = np.ones(iou.shape[0], dtype=bool)
    pairs, extra = [], []
    for j in np.argsort(-np.asarray(pred_scores), kind="stable"):
        cand = np.where(free, iou[:, j], -1.0)
        i = int(np.argmax(cand)) if len(cand) else -1
        if i >= 0 and cand[i] >= iou_thresh:
            pairs.append((i, int(j)))
            free[i] = False
        else:
            extra.append(int(j))
    return pairs, [int(i) for i in np.flatnonzero(free)], extra


@dataclass
class PerceptionReport:
    """Accumulates the metrics over images; :meth:`add` one image at a time."""

    classes: ClassList
    found: dict[str, int] = field(default_factory=dict)
    total: dict[str, int] = field(default_factory=dict)
    dx_px: list[float] = field(default_factory=list)
    dy_px: list[float] = field(default_factory=list)
    tip_px: list[float] = field(default_factory=list)
    confusion: np.ndarray | None = None
    images: int = 0
    coco: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        k = len(self.classes.ids)
        self.found = {c: 0 for c in self.classes.ids}
        self.total = {c: 0 for c in self.classes.ids}
        if self.confusion is None:
            self.confusion = np.zeros((k + 1, k + 1), dtype=np.int64)  # last row/col: background

    def add(
        self,
        truth: GroundTruth,
        pred_labels: Sequence[str],
        pred_boxes: np.ndarray,
        pred_scores: np.ndarray,
        pred_points: Sequence[tuple[float, float] | None],
    ) -> None:
        """One image: true objects against its predictions."""
        self.images += 1
        for label in truth.labels:
            self.total[label] += 1
        pred_boxes = np.asarray(pred_boxes, dtype=np.float64).reshape(-1, 4)
        centres = truth.centres
        pred_centres = 0.5 * (pred_boxes[:, :2] + pred_boxes[:, 2:])
        for i, j in centre_matches(truth.labels, centres, pred_labels, pred_boxes):
            self.found[truth.labels[i]] += 1
            self.dx_px.append(float(pred_centres[j, 0] - centres[i, 0]))
            self.dy_px.append(float(pred_centres[j, 1] - centres[i, 1]))
            p = pred_points[j]
            if p is not None and np.all(np.isfinite(truth.points[i])):
                self.tip_px.append(float(np.hypot(p[0] - truth.points[i, 0], p[1] - truth.points[i, 1])))
        index = {c: n for n, c in enumerate(self.classes.ids)}
        bg = len(self.classes.ids)
        pairs, missed, extra = confusion_pairs(truth.boxes, pred_boxes, np.asarray(pred_scores))
        for i, j in pairs:
            self.confusion[index[truth.labels[i]], index[pred_labels[j]]] += 1
        for i in missed:
            self.confusion[index[truth.labels[i]], bg] += 1
        for j in extra:
            self.confusion[bg, index[pred_labels[j]]] += 1

    def add_detections(self, truth: Sequence[Detection], found: Sequence[Detection]) -> None:
        """One image whose truth comes as detections (the renderer's, :func:`~ravencam.pipeline.world.
        truth_detections`); the points of grasper-group truths are their tips, other points are ignored."""
        tips = set(self.classes.members("grasper"))
        boxes = np.array([d.box for d in truth], dtype=np.float64).reshape(-1, 4)
        points = np.array(
            [d.point if d.point is not None and d.label in tips else (np.nan, np.nan) for d in truth],
            dtype=np.float64,
        ).reshape(-1, 2)
        self.add(
            GroundTruth(tuple(d.label for d in truth), boxes, points),
            [d.label for d in found],
            np.array([d.box for d in found], dtype=np.float64).reshape(-1, 4),
            np.array([d.score for d in found], dtype=np.float64),
            [d.point for d in found],
        )

    def accuracy(self, labels: Sequence[str] | None = None) -> float:
        """Found / total over ``labels`` (default all classes); NaN when there is no such object."""
        labels = self.classes.ids if labels is None else labels
        total = sum(self.total[c] for c in labels)
        return sum(self.found[c] for c in labels) / total if total else math.nan

    @staticmethod
    def _rms(values: list[float]) -> float:
        return float(np.sqrt(np.mean(np.square(values)))) if values else math.nan

    def summary(self) -> dict[str, Any]:
        """Every figure as a JSON-ready dict (NaN as None)."""
        groups = {g: list(self.classes.members(g)) for g in GROUPS if self.classes.members(g)}
        out: dict[str, Any] = {
            "images": self.images,
            "accuracy": self.accuracy(),
            "per_class": {
                c: {"found": self.found[c], "total": self.total[c], "accuracy": self.accuracy([c])}
                for c in self.classes.ids
            },
            "per_group": {
                g: {
                    "found": sum(self.found[c] for c in m),
                    "total": sum(self.total[c] for c in m),
                    "accuracy": self.accuracy(m),
                }
                for g, m in groups.items()
            },
            "rms_centre_error_px": {
                "horizontal": self._rms(self.dx_px),
                "vertical": self._rms(self.dy_px),
                "matches": len(self.dx_px),
            },
            "tip_error_px": {
                "mean": float(np.mean(self.tip_px)) if self.tip_px else math.nan,
                "median": float(np.median(self.tip_px)) if self.tip_px else math.nan,
                "rms": self._rms(self.tip_px),
                "count": len(self.tip_px),
            },
            "confusion": {
                "labels": list(self.classes.ids) + ["background"],
                "rows_true_cols_predicted": self.confusion.tolist(),
            },
            "group_confusion": self.group_confusion(),
            "coco": dict(self.coco),
        }
        return _nan_to_none(out)

    def group_confusion(self) -> dict[str, dict[str, Any]]:
        """Per group: how often an object matched (IoU ≥ 0.5) to a detection of its group got another
        class of the group — for graspers the left/right swap rate, for blocks red/green confusion."""
        index = {c: n for n, c in enumerate(self.classes.ids)}
        out = {}
        for g in GROUPS:
            members = [index[c] for c in self.classes.members(g)]
            if len(members) < 2:
                continue
            block = self.confusion[np.ix_(members, members)]
            matched = int(block.sum())
            confused = matched - int(np.trace(block))
            out[g] = {
                "classes": list(self.classes.members(g)),
                "matched": matched,
                "confused": confused,
                "rate": confused / matched if matched else math.nan,
            }
        return out


def _nan_to_none(obj: Any) -> Any:
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_nan_to_none(v) for v in obj]
    return obj


def coco_map(
    classes: ClassList,
    truths: Sequence[GroundTruth],
    predictions: Sequence[Sequence[Any]],
    sizes: Sequence[tuple[int, int]],
) -> dict[str, float]:
    """COCO box and mask AP (pycocotools) of ``predictions[i]`` (Detections with RLE masks) against
    ``truths[i]`` (with masks), images of ``sizes[i]`` = (height, width).

    Returns ``bbox_AP``, ``bbox_AP50``, ``segm_AP``, ``segm_AP50`` (NaN where no object exists).
    """
    from pycocotools import mask as mask_utils
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    cat = {c: n + 1 for n, c in enumerate(classes.ids)}
    gt: dict[str, Any] = {
        "images": [],
        "annotations": [],
        "categories": [{"id": v, "name": k} for k, v in cat.items()],
    }
    dts: list[dict[str, Any]] = []
    for img_id, (truth, preds, (h, w)) in enumerate(zip(truths, predictions, sizes)):
        gt["images"].append({"id": img_id, "width": w, "height": h})
        for k, label in enumerate(truth.labels):
            x1, y1, x2, y2 = (float(v) for v in truth.boxes[k])
            ann = {
                "id": len(gt["annotations"]) + 1,
                "image_id": img_id,
                "category_id": cat[label],
                "bbox": [x1, y1, x2 - x1, y2 - y1],
                "area": (x2 - x1) * (y2 - y1),
                "iscrowd": 0,
            }
            if truth.rles is not None or truth.masks is not None:
                if truth.rles is not None:
                    rle = {"size": truth.rles[k]["size"], "counts": truth.rles[k]["counts"].encode("ascii")}
                else:
                    rle = mask_utils.encode(np.asfortranarray(truth.masks[k].astype(np.uint8)))
                ann["segmentation"] = rle
                ann["area"] = float(mask_utils.area(rle))
            gt["annotations"].append(ann)
        for d in preds:
            x1, y1, x2, y2 = d.box
            entry = {
                "image_id": img_id,
                "category_id": cat[d.label],
                "score": d.score,
                "bbox": [x1, y1, x2 - x1, y2 - y1],
            }
            if d.mask is not None:
                entry["segmentation"] = {"size": d.mask["size"], "counts": d.mask["counts"].encode("ascii")}
            dts.append(entry)
    out = {"bbox_AP": math.nan, "bbox_AP50": math.nan, "segm_AP": math.nan, "segm_AP50": math.nan}
    if not gt["annotations"]:
        return out
    with (
        contextlib.redirect_stdout(io.StringIO()),
        warnings.catch_warnings(),
    ):  # pycocotools prints its tables
        warnings.simplefilter("ignore", DeprecationWarning)  # and predates numpy 2's __array__(copy=)
        coco_gt = COCO()
        coco_gt.dataset = gt
        coco_gt.createIndex()
        kinds = ["bbox"] + (
            ["segm"]
            if all(t.masks is not None or t.rles is not None for t in truths)
            and all("segmentation" in e for e in dts)
            else []
        )
        for kind in kinds:
            if not dts:
                out[f"{kind}_AP"], out[f"{kind}_AP50"] = 0.0, 0.0
                continue
            # loadRes reads entries with a bbox as box results (and overwrites their segmentation)
            drop = "segmentation" if kind == "bbox" else "bbox"
            res = coco_gt.loadRes([{k: v for k, v in e.items() if k != drop} for e in dts])
            ev = COCOeval(coco_gt, res, iouType=kind)
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
            out[f"{kind}_AP"], out[f"{kind}_AP50"] = float(ev.stats[0]), float(ev.stats[1])
    return out
