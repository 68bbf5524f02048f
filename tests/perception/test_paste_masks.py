"""The masks pasted on their boxes only are torchvision's pasted masks, pixel for pixel."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torchvision.models.detection.roi_heads import paste_masks_in_image

from ravencam.perception.detector import paste_masks

HEIGHT, WIDTH = 90, 160


@st.composite
def boxes_and_probs(draw):
    n = draw(st.integers(0, 4))
    boxes = []
    for _ in range(n):
        # roi_heads clips its boxes to the image; a box may be thin, or lie on a border
        x0 = draw(st.floats(0, WIDTH - 0.5, allow_nan=False))
        y0 = draw(st.floats(0, HEIGHT - 0.5, allow_nan=False))
        x1 = draw(st.floats(x0 + 0.1, WIDTH, allow_nan=False))
        y1 = draw(st.floats(y0 + 0.1, HEIGHT, allow_nan=False))
        boxes.append((x0, y0, x1, y1))
    seed = draw(st.integers(0, 2**31 - 1))
    probs = torch.rand(n, 1, 28, 28, generator=torch.Generator().manual_seed(seed))
    return torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4), probs


@settings(max_examples=150, deadline=None)
@given(boxes_and_probs(), st.sampled_from([0.3, 0.5, 0.7]))
def test_pasted_on_the_box_is_torchvisions_paste_then_threshold(data, thresh):
    boxes, probs = data
    expected = (paste_masks_in_image(probs, boxes, (HEIGHT, WIDTH))[:, 0] > thresh).numpy()
    got = paste_masks(probs, boxes, HEIGHT, WIDTH, thresh)
    assert len(got) == len(expected)
    for a, b in zip(got, expected):
        assert a.shape == (HEIGHT, WIDTH) and a.dtype == bool
        np.testing.assert_array_equal(a, b)


def test_no_boxes_no_masks():
    assert paste_masks(torch.zeros(0, 1, 28, 28), torch.zeros(0, 4), HEIGHT, WIDTH) == []


def test_a_sure_mask_fills_its_box_and_nothing_else():
    box = torch.tensor([[20.0, 10.0, 60.0, 40.0]])
    (mask,) = paste_masks(torch.ones(1, 1, 28, 28), box, HEIGHT, WIDTH)
    ys, xs = np.nonzero(mask)
    # torchvision's one-cell border widens the box by 2/28 of its size, then its edge cells fade
    assert 17 <= xs.min() <= 21 and 59 <= xs.max() <= 63
    assert 8 <= ys.min() <= 11 and 39 <= ys.max() <= 42
    assert mask[25, 40] and not mask[60, 100]
