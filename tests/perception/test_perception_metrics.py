"""Metric unit tests with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ravencam.config import DEFAULT_CLASSES
from ravencam.geometry.detections import Detection
from ravencam.perception.detector import encode_mask
from ravencam.perception.metrics import GroundTruth, PerceptionReport, box_iou, centre_matches, coco_map


def truth(labels, boxes, points=None, masks=None):
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    pts = np.full((len(labels), 2), np.nan) if points is None else np.asarray(points, dtype=np.float64)
    return GroundTruth(tuple(labels), boxes, pts, masks)


def test_one_prediction_matches_at_most_one_object():
    centres = np.array([[10.0, 10.0], [12.0, 10.0]])
    assert len(centre_matches(["red_block"] * 2, centres, ["red_block"], np.array([[0, 0, 20, 20]]))) == 1


def test_matching_is_maximal_not_greedy():
    # Prediction 0 covers both objects, prediction 1 only the first: greedy by order finds 1, the best is 2.
    centres = np.array([[5.0, 5.0], [15.0, 5.0]])
    preds = np.array([[0, 0, 20, 10], [0, 0, 10, 10]])
    assert sorted(centre_matches(["red_block"] * 2, centres, ["red_block"] * 2, preds)) == [(0, 1), (1, 0)]


def test_class_must_match_and_centre_must_be_inside():
    centres = np.array([[5.0, 5.0]])
    assert centre_matches(["red_block"], centres, ["green_block"], np.array([[0, 0, 10, 10]])) == []
    assert centre_matches(["red_block"], centres, ["red_block"], np.array([[6, 0, 10, 10]])) == []
    assert centre_matches([], np.zeros((0, 2)), ["red_block"], np.array([[0, 0, 1, 1]])) == []


def test_box_iou_known_values():
    iou = box_iou(np.array([[0, 0, 10, 10]]), np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]]))
    assert iou.tolist() == [[1.0, pytest.approx(1 / 3), 0.0]]


def test_report_accuracy_errors_tips_and_confusion():
    r = PerceptionReport(DEFAULT_CLASSES)
    t = truth(
        ["left_grasper", "right_grasper", "red_block", "green_block"],
        [[0, 0, 20, 20], [40, 0, 60, 20], [0, 40, 10, 50], [40, 40, 50, 50]],
        points=[[18, 18], [42, 2], [np.nan, np.nan], [np.nan, np.nan]],
    )
    # left/right swapped (both found by nothing), red found with a 3 px / 4 px offset, green called red
    labels = ["right_grasper", "left_grasper", "red_block", "red_block"]
    boxes = [[0, 0, 20, 20], [40, 0, 60, 20], [3, 44, 13, 54], [40, 40, 50, 50]]
    r.add(t, labels, np.array(boxes), np.array([0.9, 0.8, 0.7, 0.6]), [(18, 18), (42, 2), None, None])
    s = r.summary()
    assert s["accuracy"] == 0.25 and s["per_group"]["grasper"]["accuracy"] == 0.0
    assert s["per_group"]["block"] == {"found": 1, "total": 2, "accuracy": 0.5}
    assert s["rms_centre_error_px"] == {"horizontal": 3.0, "vertical": 4.0, "matches": 1}
    assert s["tip_error_px"]["count"] == 0 and s["tip_error_px"]["mean"] is None
    cm = np.array(s["confusion"]["rows_true_cols_predicted"])
    assert cm[0, 1] == 1 and cm[1, 0] == 1  # the swap shows off the diagonal
    assert cm[3, 2] == 1 and cm[2, 2] == 0 and cm[2, 4] == 1 and cm[4, 2] == 1  # red box off by IoU < 0.5


def test_tip_error_and_rms_over_images():
    r = PerceptionReport(DEFAULT_CLASSES)
    for dx in (3.0, -3.0):
        t = truth(["left_grasper"], [[0, 0, 20, 20]], points=[[18, 10]])
        r.add(t, ["left_grasper"], np.array([[dx, 0, 20 + dx, 20]]), np.array([0.9]), [(18 + dx, 14)])
    s = r.summary()
    assert s["rms_centre_error_px"]["horizontal"] == pytest.approx(3.0)
    assert s["tip_error_px"]["mean"] == pytest.approx(5.0) and s["tip_error_px"]["count"] == 2
    assert math.isnan(PerceptionReport(DEFAULT_CLASSES).accuracy())


def test_coco_map_perfect_and_wrong_predictions():
    masks = np.zeros((2, 40, 60), np.uint8)
    masks[0, 5:15, 5:25] = 1
    masks[1, 20:35, 30:50] = 1
    t = truth(["red_block", "green_block"], [[5, 5, 25, 15], [30, 20, 50, 35]], masks=masks)
    good = [
        Detection("red_block", 0.9, (5, 5, 25, 15), mask=encode_mask(masks[0])),
        Detection("green_block", 0.8, (30, 20, 50, 35), mask=encode_mask(masks[1])),
    ]
    m = coco_map(DEFAULT_CLASSES, [t], [good], [(40, 60)])
    assert m["bbox_AP"] == pytest.approx(1.0) and m["segm_AP"] == pytest.approx(1.0)
    swapped = [Detection("green_block", 0.9, (5, 5, 25, 15), mask=encode_mask(masks[0]))]
    m = coco_map(DEFAULT_CLASSES, [t], [swapped], [(40, 60)])
    assert m["bbox_AP"] == 0.0 and m["segm_AP50"] == 0.0
    as_rle = GroundTruth(t.labels, t.boxes, t.points, rles=tuple(encode_mask(mk) for mk in masks))
    assert coco_map(DEFAULT_CLASSES, [as_rle], [good], [(40, 60)])["segm_AP"] == pytest.approx(1.0)


def test_group_confusion_counts_swaps_within_a_group_only():
    report = PerceptionReport(DEFAULT_CLASSES)
    nan2 = np.full((4, 2), np.nan)
    boxes = np.array([[0, 0, 10, 10], [20, 0, 30, 10], [40, 0, 50, 10], [60, 0, 70, 10]], float)
    truth = GroundTruth(("left_grasper", "right_grasper", "red_block", "green_block"), boxes, nan2)
    # left/right swapped, red right, green seen as a left grasper (a cross-group error)
    report.add(
        truth, ["right_grasper", "left_grasper", "red_block", "left_grasper"], boxes, np.ones(4), [None] * 4
    )
    report.add(
        truth, ["left_grasper", "right_grasper", "red_block", "green_block"], boxes, np.ones(4), [None] * 4
    )
    g = report.summary()["group_confusion"]
    assert g["grasper"] == {
        "classes": ["left_grasper", "right_grasper"],
        "matched": 4,
        "confused": 2,
        "rate": 0.5,
    }
    assert g["block"] == {"classes": ["red_block", "green_block"], "matched": 3, "confused": 0, "rate": 0.0}
    assert PerceptionReport(DEFAULT_CLASSES).summary()["group_confusion"]["block"]["rate"] is None


def test_truth_given_as_detections_keeps_grasper_tips_only():
    truth = [
        Detection("left_grasper", 1.0, (0, 0, 40, 20), (38.0, 10.0)),
        Detection("red_block", 1.0, (50, 50, 60, 60), (55.0, 56.0)),
    ]
    found = [
        Detection("left_grasper", 0.9, (1, 0, 41, 20), (36.0, 10.0)),
        Detection("red_block", 0.8, (51, 50, 61, 60), None),
    ]
    report = PerceptionReport(DEFAULT_CLASSES)
    report.add_detections(truth, found)
    s = report.summary()
    assert s["accuracy"] == 1.0 and s["tip_error_px"]["count"] == 1
    assert s["tip_error_px"]["median"] == pytest.approx(2.0)
    assert s["rms_centre_error_px"]["horizontal"] == pytest.approx(1.0)
