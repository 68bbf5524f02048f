"""Evaluate a detector on an annotated dataset: the paper's figures, the confusion matrix, COCO mAP."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ravencam.config import ClassList
from ravencam.errors import InputError
from ravencam.geometry.detections import Detection
from ravencam.perception.annotations import Annotations
from ravencam.perception.augment import boxes_from_masks
from ravencam.perception.dataset import decode_rle, load_sample
from ravencam.perception.detector import Detector, encode_mask
from ravencam.perception.metrics import GroundTruth, PerceptionReport, coco_map

__all__ = ["CLASS_COLOURS_BGR", "Evaluation", "draw_detections", "evaluate_detector", "prediction_sheet"]

CLASS_COLOURS_BGR = [(255, 160, 0), (0, 160, 255), (40, 40, 230), (40, 200, 40), (200, 0, 200), (0, 220, 220)]


@dataclass(frozen=True)
class Evaluation:
    """The report and, per image, its picture (RGB), truth and predictions."""

    report: PerceptionReport
    images: tuple[np.ndarray, ...]
    truths: tuple[GroundTruth, ...]
    predictions: tuple[tuple[Detection, ...], ...]
    by_file: dict[str, tuple[Detection, ...]] = field(default_factory=dict)  # every image's detections


def evaluate_detector(
    detector: Detector,
    annotations: Annotations,
    *,
    batch_size: int = 2,
    keep_images: int = 8,
    on_image: Callable[[int, int], None] | None = None,
) -> Evaluation:
    """Run ``detector`` over every image of ``annotations`` (``batch_size`` images per forward pass, as
    a stereo pair) and measure it. ``on_image(done, total)`` reports progress; the first ``keep_images``
    images are kept for the prediction sheet."""
    classes = annotations.classes
    if detector.classes.ids != classes.ids:
        raise InputError(
            f"the model's classes {list(detector.classes.ids)} differ from the dataset's {list(classes.ids)}"
        )
    index = {c: classes.index_of(c) for c in classes.ids}
    report = PerceptionReport(classes)
    truths: list[GroundTruth] = []
    preds: list[tuple[Detection, ...]] = []
    sizes: list[tuple[int, int]] = []
    kept: list[np.ndarray] = []
    by_file: dict[str, tuple[Detection, ...]] = {}
    images = annotations.images
    for start in range(0, len(images), batch_size):
        samples = [load_sample(im, index) for im in images[start : start + batch_size]]
        groups: dict[tuple[int, int], list[int]] = {}
        for k, s in enumerate(samples):  # a batch shares one size at native resolution
            groups.setdefault(s.image.shape[:2], []).append(k)
        dets: list[tuple[Detection, ...]] = [()] * len(samples)
        for members in groups.values():
            for k, d in zip(members, detector.detect([samples[k].image for k in members])):
                dets[k] = d
        for im, s, d in zip(images[start : start + batch_size], samples, dets):
            by_file[im.file_name] = d
            truth = GroundTruth(
                labels=tuple(classes.ids[int(lbl) - 1] for lbl in s.labels),
                boxes=boxes_from_masks(s.masks).astype(np.float64),
                points=s.points,
            )
            report.add(
                truth,
                [x.label for x in d],
                np.array([x.box for x in d]).reshape(-1, 4),
                np.array([x.score for x in d]),
                [x.point for x in d],
            )
            # masks as RLE: a whole dataset of full-size masks would not fit in memory
            rles = tuple(encode_mask(m) for m in s.masks) if detector.with_masks else None
            truths.append(GroundTruth(truth.labels, truth.boxes, truth.points, rles=rles))
            preds.append(d)
            sizes.append(s.image.shape[:2])
            if len(kept) < keep_images:
                kept.append(s.image)
        if on_image is not None:
            on_image(min(start + batch_size, len(images)), len(images))
    report.coco = coco_map(classes, truths, preds, sizes)
    return Evaluation(
        report=report,
        images=tuple(kept),
        truths=tuple(GroundTruth(t.labels, t.boxes, t.points) for t in truths[: len(kept)]),
        predictions=tuple(preds[: len(kept)]),
        by_file=by_file,
    )


def draw_detections(
    image_bgr: np.ndarray,
    detections: Sequence[Detection],
    classes: ClassList,
    truth: GroundTruth | None = None,
) -> np.ndarray:
    """A copy of ``image_bgr`` with masks (tinted), boxes, labels with scores and jaw-tip points; true
    boxes, when given, as thin white outlines."""
    out = image_bgr.copy()
    scale = max(out.shape[0] / 480.0, 0.35)
    colour = {c: CLASS_COLOURS_BGR[n % len(CLASS_COLOURS_BGR)] for n, c in enumerate(classes.ids)}
    for d in detections:
        if d.mask is not None:
            m = decode_rle(d.mask).astype(bool)
            out[m] = (0.55 * out[m] + 0.45 * np.array(colour[d.label])).astype(np.uint8)
    if truth is not None:
        for b in truth.boxes:
            cv2.rectangle(out, (int(b[0]), int(b[1])), (int(b[2]) - 1, int(b[3]) - 1), (255, 255, 255), 1)
    for d in detections:
        x1, y1, x2, y2 = (round(v) for v in d.box)
        cv2.rectangle(out, (x1, y1), (x2 - 1, y2 - 1), colour[d.label], max(1, int(2 * scale)))
        cv2.putText(
            out,
            f"{classes.name_of(d.label)} {d.score:.2f}",
            (x1, max(y1 - 3, 10)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45 * scale,
            colour[d.label],
            1,
            cv2.LINE_AA,
        )
        if d.point is not None:
            cv2.drawMarker(
                out,
                (int(d.point[0]), int(d.point[1])),
                (255, 255, 255),
                cv2.MARKER_CROSS,
                max(6, int(14 * scale)),
                max(1, int(2 * scale)),
            )
    return out


def prediction_sheet(evaluation: Evaluation, classes: ClassList, path: str | Path, columns: int = 2) -> Path:
    """Write a PNG grid of the kept images with their predictions and true boxes."""
    tiles = [
        draw_detections(cv2.cvtColor(im, cv2.COLOR_RGB2BGR), p, classes, t)
        for im, p, t in zip(evaluation.images, evaluation.predictions, evaluation.truths)
    ]
    if not tiles:
        raise InputError("no images to draw")
    h = max(t.shape[0] for t in tiles)
    w = max(t.shape[1] for t in tiles)
    rows = -(-len(tiles) // columns)
    sheet = np.zeros((rows * h, columns * w, 3), dtype=np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * h : r * h + t.shape[0], c * w : c * w + t.shape[1]] = t
    path = Path(path)
    if not cv2.imwrite(str(path), sheet):
        raise InputError(f"{path}: cannot write the PNG")
    return path
