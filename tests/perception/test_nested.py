"""Nested same-class detections: a weaker box within a stronger one (a part beside its whole) is dropped,
nothing else is."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.errors import ConfigError
from ravencam.perception.detector import nested_keep


def _inside(a, b) -> float:
    """The share of box ``a``'s area inside box ``b``."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return w * h / ((a[2] - a[0]) * (a[3] - a[1])) if w > 0 and h > 0 else 0.0


def test_a_grasper_cut_by_the_border_and_its_jaws_are_one_detection():
    # the demo's frames: the whole grasper and its jaws' part, IoU 0.48 (under NMS's 0.5)
    boxes = np.array([[0, 74, 472, 417], [0, 74, 707, 551], [721, 0, 1250, 382]], float)
    scores = np.array([0.70, 0.99, 0.99])
    labels = np.array([1, 1, 2])
    assert list(nested_keep(boxes, scores, labels)) == [1, 2]
    # two blocks side by side, or one above the other's corner, stay two
    blocks = np.array([[100, 100, 150, 150], [140, 100, 190, 150], [145, 140, 200, 200]], float)
    assert sorted(nested_keep(blocks, np.array([0.9, 0.8, 0.7]), np.array([3, 3, 3]))) == [0, 1, 2]
    # a weaker loose box around two blocks does not take their own boxes with it, nor they it
    loose = np.array([[0, 0, 100, 100], [10, 10, 50, 50], [55, 55, 95, 95]], float)
    assert sorted(nested_keep(loose, np.array([0.6, 0.9, 0.8]), np.array([3, 3, 3]))) == [0, 1, 2]


@st.composite
def detections(draw):
    n = draw(st.integers(0, 12))
    x0 = draw(st.lists(st.floats(0, 200), min_size=n, max_size=n))
    y0 = draw(st.lists(st.floats(0, 200), min_size=n, max_size=n))
    w = draw(st.lists(st.floats(1, 120), min_size=n, max_size=n))
    h = draw(st.lists(st.floats(1, 120), min_size=n, max_size=n))
    boxes = np.array([[a, b, a + c, b + d] for a, b, c, d in zip(x0, y0, w, h)], float).reshape(-1, 4)
    scores = np.array(draw(st.lists(st.floats(0, 1), min_size=n, max_size=n)), float)
    labels = np.array(draw(st.lists(st.integers(1, 3), min_size=n, max_size=n)), int)
    return boxes, scores, labels


@settings(max_examples=300, deadline=None)
@given(detections(), st.floats(0.05, 1.0))
def test_a_box_within_a_stronger_kept_one_of_its_class_is_dropped_and_no_other(dets, inside):
    boxes, scores, labels = dets
    keep = nested_keep(boxes, scores, labels, inside)
    assert len(set(keep.tolist())) == len(keep) and set(keep.tolist()) <= set(range(len(boxes)))
    assert all(scores[keep[i]] >= scores[keep[i + 1]] for i in range(len(keep) - 1))
    for n, i in enumerate(keep):  # no kept box lies within a stronger kept one of its class
        assert all(labels[k] != labels[i] or _inside(boxes[i], boxes[k]) < inside for k in keep[:n])
    for i in set(range(len(boxes))) - set(keep.tolist()):
        assert any(
            labels[k] == labels[i] and scores[k] >= scores[i] and _inside(boxes[i], boxes[k]) >= inside
            for k in keep
        )
    for label in set(labels.tolist()):  # the strongest of each class stays; classes do not meet
        own = np.flatnonzero(labels == label)
        assert own[np.argmax(scores[own])] in keep
        alone = nested_keep(boxes[own], scores[own], labels[own], inside)
        assert sorted(own[alone].tolist()) == sorted(k for k in keep.tolist() if labels[k] == label)


@pytest.mark.parametrize("value", [0.0, -0.1, 1.5])
def test_a_nested_share_outside_0_1_is_one_sentence(tiny_run, value):
    from ravencam.perception.detector import Detector

    with pytest.raises(
        ConfigError, match=rf"^nested_inside = {value} must lie in \(0, 1\] \(or None: keep nested boxes\)$"
    ):
        Detector.from_checkpoint(tiny_run.out / "best.pt", device="cpu", nested_inside=value)
