"""COCO RLE written by the scene layer equals pycocotools' own, and decodes back."""

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from pycocotools import mask as coco_mask

from ravencam.errors import InputError
from ravencam.scene.rle import decode_rle, decode_rle_crop, encode_rle, mask_polygons

masks = st.tuples(st.integers(1, 30), st.integers(1, 30)).flatmap(
    lambda hw: arrays(np.bool_, hw, elements=st.booleans())
)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(mask=masks)
def test_rle_matches_pycocotools_and_round_trips(mask):
    ours = encode_rle(mask)
    theirs = coco_mask.encode(np.asfortranarray(mask.astype(np.uint8)))
    assert ours["counts"] == theirs["counts"].decode("ascii")
    assert ours["size"] == [int(s) for s in theirs["size"]]
    assert np.array_equal(decode_rle(ours), mask)
    cols = np.flatnonzero(mask.any(axis=0))
    if cols.size:  # the column hint changes nothing
        assert encode_rle(mask, (int(cols[0]), int(cols[-1]) + 1)) == ours
    assert np.array_equal(decode_rle({"size": theirs["size"], "counts": theirs["counts"]}), mask)  # bytes


@settings(max_examples=200, derandomize=True, deadline=None)
@given(mask=masks, a=st.integers(-3, 33), b=st.integers(-3, 33))
def test_decoding_some_columns_decodes_just_those(mask, a, b):
    x0, x1 = min(a, b), max(a, b)
    expected = np.zeros_like(mask)
    expected[:, max(0, x0) : max(0, x1)] = mask[:, max(0, x0) : max(0, x1)]
    assert np.array_equal(decode_rle(encode_rle(mask), (x0, x1)), expected)
    crop, (cx, cy) = decode_rle_crop(encode_rle(mask), (x0, x1))
    rows, cols = np.nonzero(expected)
    if rows.size:  # the smallest crop that holds the mask
        assert (cx, cy) == (cols.min(), rows.min())
        assert np.array_equal(crop, expected[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1])
    else:
        assert crop.size == 0


def test_uncompressed_counts_decode_too():
    mask = np.zeros((4, 5), bool)
    mask[1:3, 2] = True
    assert np.array_equal(decode_rle({"size": [4, 5], "counts": [9, 2, 9]}), mask)


def test_polygons_outline_each_connected_part():
    mask = np.zeros((40, 60), bool)
    mask[5:15, 5:20] = True
    mask[25:35, 30:50] = True
    polys = mask_polygons(mask)
    assert len(polys) == 2
    for poly in polys:  # vertices sit on boundary pixel centres (i + 0.5)
        assert np.all(poly % 1 == 0.5)
        xs, ys = (poly - 0.5).astype(int).T
        assert mask[ys, xs].all()


@pytest.mark.parametrize(
    "counts, message",
    [
        ([2, 20], "the runs sum to 22 px, more than the 12 px of its size [3, 4]"),
        ([3, -1, 2], "a run of -1 px; runs are lengths, 0 or more"),
        ("a", "the string ends inside a number"),
        ("0~", "a character outside '0'…'o'"),
        ("0é", "not a COCO counts string"),
    ],
)
def test_malformed_counts_are_one_sentence(counts, message):
    with pytest.raises(InputError, match=re.escape(message)):
        decode_rle({"size": [3, 4], "counts": counts})
