"""Augmentation keeps masks, boxes, points and labels consistent; flips swap laterality."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.config import DEFAULT_CLASSES
from ravencam.perception.augment import (
    Augment,
    Sample,
    affine,
    boxes_from_masks,
    canny_blend,
    color_jitter,
    hflip,
    laterality_swap,
)

LEFT, RIGHT, RED, GREEN = (DEFAULT_CLASSES.index_of(c) for c in DEFAULT_CLASSES.ids)


def rect_sample(rects, labels, w=64, h=48, points=None):
    image = np.zeros((h, w, 3), np.uint8)
    masks = np.zeros((len(rects), h, w), np.uint8)
    for k, (x1, y1, x2, y2) in enumerate(rects):
        masks[k, y1:y2, x1:x2] = 1
        image[y1:y2, x1:x2] = (200, 40 + 50 * k, 30)
    pts = np.full((len(rects), 2), np.nan) if points is None else np.asarray(points, dtype=np.float64)
    return Sample(image=image, masks=masks, labels=np.asarray(labels, dtype=np.int64), points=pts)


def test_laterality_swap_pairs_left_and_right():
    swap = laterality_swap(DEFAULT_CLASSES)
    assert swap.tolist() == [0, RIGHT, LEFT, RED, GREEN]


def test_boxes_are_tight_in_continuous_pixels():
    s = rect_sample([(3, 4, 6, 9)], [RED])
    assert boxes_from_masks(s.masks).tolist() == [[3, 4, 6, 9]]
    assert boxes_from_masks(np.zeros((1, 5, 5), np.uint8)).tolist() == [[0, 0, 0, 0]]


@settings(derandomize=True, max_examples=40, deadline=None)
@given(
    x1=st.integers(0, 50),
    y1=st.integers(0, 40),
    w=st.integers(1, 13),
    h=st.integers(1, 7),
    px=st.floats(0, 1),
    py=st.floats(0, 1),
)
def test_flip_mirrors_box_mask_point_and_swaps_labels(x1, y1, w, h, px, py):
    rect = (x1, y1, x1 + w, y1 + h)
    point = (x1 + px * w, y1 + py * h)
    s = rect_sample([rect, (0, 0, 2, 2)], [LEFT, RED], points=[point, (np.nan, np.nan)])
    f = hflip(s, laterality_swap(DEFAULT_CLASSES))
    assert f.labels.tolist() == [RIGHT, RED]
    assert f.boxes[0].tolist() == [64 - rect[2], rect[1], 64 - rect[0], rect[3]]
    assert f.points[0].tolist() == pytest.approx([64 - point[0], point[1]])
    assert np.array_equal(f.image, s.image[:, ::-1]) and np.array_equal(f.masks, s.masks[:, :, ::-1])
    back = hflip(f, laterality_swap(DEFAULT_CLASSES))
    assert np.array_equal(back.masks, s.masks) and back.labels.tolist() == s.labels.tolist()


@pytest.mark.parametrize("angle, scale", [(0.0, 1.0), (10.0, 1.0), (-8.0, 1.15), (5.0, 0.8)])
def test_affine_moves_points_with_their_masks(angle, scale):
    s = rect_sample([(20, 16, 40, 30)], [RED], points=[(30.0, 23.0)])  # the point at the mask's centre
    a = affine(s, angle, scale)
    ys, xs = np.nonzero(a.masks[0])
    centre = np.array([xs.mean() + 0.5, ys.mean() + 0.5])
    assert np.allclose(a.points[0], centre, atol=0.75)
    x1, y1, x2, y2 = a.boxes[0]
    assert x1 <= a.points[0, 0] <= x2 and y1 <= a.points[0, 1] <= y2
    assert a.masks.sum() == pytest.approx(s.masks.sum() * scale**2, rel=0.12)


def test_affine_identity_is_exact():
    s = rect_sample([(20, 16, 40, 30)], [RED], points=[(31.0, 22.5)])
    a = affine(s, 0.0, 1.0)
    assert np.array_equal(a.masks, s.masks) and np.array_equal(a.image, s.image)
    assert a.points.tolist() == s.points.tolist()


def test_affine_drops_objects_pushed_out_of_the_image():
    s = rect_sample([(0, 0, 3, 3), (25, 20, 40, 30)], [RED, GREEN], points=[(1.5, 1.5), (32, 25)])
    a = affine(s, 0.0, 1.6)  # zooming in about the centre pushes the corner square out
    assert a.labels.tolist() == [GREEN] and len(a.masks) == 1 and a.points.shape == (1, 2)


def test_canny_blend_and_jitter_change_pixels_only():
    s = rect_sample([(10, 10, 30, 30)], [RED])
    for out in (canny_blend(s, 0.5), color_jitter(s, 0.2, 0.2, 0.3, 3.0)):
        assert not np.array_equal(out.image, s.image)
        assert np.array_equal(out.masks, s.masks) and out.labels.tolist() == s.labels.tolist()
    edges = canny_blend(s, 1.0).image
    assert set(np.unique(edges)) <= {0, 255} and edges[10, 10:30].max() == 255  # the square's outline


def test_small_hue_jitter_keeps_red_red():
    s = rect_sample([(10, 10, 30, 30)], [RED])
    out = color_jitter(s, hue_deg=4.0).image[20, 20].astype(int)
    assert out[0] > 3 * max(out[1], out[2], 1) // 2


def test_augment_is_reproducible_and_consistent():
    s = rect_sample([(5, 5, 20, 15), (40, 20, 60, 40)], [LEFT, GREEN], points=[(19.0, 10.0), (50.0, 30.0)])
    aug = Augment(DEFAULT_CLASSES, flip_p=0.5, affine_p=1.0)
    a = aug(s, np.random.default_rng(3))
    b = aug(s, np.random.default_rng(3))
    assert np.array_equal(a.image, b.image) and np.array_equal(a.masks, b.masks)
    flipped = 0
    for seed in range(20):
        out = aug(s, np.random.default_rng(seed))
        assert len(out.masks) == len(out.labels) == len(out.points)
        flipped += int(RIGHT in out.labels.tolist())
        for m, p in zip(out.masks, out.points):
            if np.all(np.isfinite(p)):
                x1, y1, x2, y2 = boxes_from_masks(m[None])[0]
                assert x1 - 1 <= p[0] <= x2 + 1 and y1 - 1 <= p[1] <= y2 + 1
    assert 4 <= flipped <= 16  # about half the draws flip, and a flipped left grasper is a right one
