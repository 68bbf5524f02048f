"""Majority vote, confusion matrices and kappa against answers computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.evaluation.agreement import (
    cohen_kappa,
    confusion_matrix,
    fleiss_kappa,
    majority,
    observed_agreement,
)


@pytest.mark.parametrize(
    ("choices", "expected"),
    [
        (["in"], "in"),
        (["in", "in", "none"], "in"),
        (["in", "out", "out"], "out"),
        (["none", "in"], "none"),  # a tie with no-move: do not move
        (["in", "out", "none"], "none"),  # three-way tie including none
        (["up", "up", "down", "down", "none"], None),  # the two moves lead, none trails: no answer
        (["left", "right"], None),
        (["left", "left", "right", "right", "none", "none"], "none"),
    ],
)
def test_majority_and_its_ties(choices, expected):
    assert majority(choices) == expected


def test_majority_of_nothing_is_an_error():
    with pytest.raises(ValueError, match="majority of no choices"):
        majority([])


def test_confusion_matrix_rows_desired_columns_proposed():
    m = confusion_matrix(["in", "in", "none", "out"], ["in", "none", "none", "in"], ("in", "out", "none"))
    np.testing.assert_array_equal(m, [[1, 0, 1], [1, 0, 0], [0, 0, 1]])
    assert m.dtype == np.int64
    with pytest.raises(ValueError, match=r"'sideways' is not one of the labels \['in', 'out', 'none'\]"):
        confusion_matrix(["sideways"], ["in"], ("in", "out", "none"))
    with pytest.raises(ValueError, match="2 desired and 1 proposed values"):
        confusion_matrix(["in", "in"], ["in"], ("in", "out", "none"))


def test_cohen_kappa_two_by_two():
    # 50 items: both yes 20, yes/no 5, no/yes 10, both no 15. p_o = 35/50 = 0.7;
    # rows 25, 25 and columns 30, 20: p_e = (25·30 + 25·20)/2500 = 0.5; κ = 0.2/0.5 = 0.4.
    m = np.array([[20, 5], [10, 15]])
    assert observed_agreement(m) == pytest.approx(0.7)
    assert cohen_kappa(m) == pytest.approx(0.4)


def test_cohen_kappa_three_by_three():
    # rows (2, 0, 2), columns (1, 1, 2), n = 4: p_o = 2/4, p_e = (2·1 + 0·1 + 2·2)/16 = 6/16,
    # κ = (1/2 − 3/8)/(1 − 3/8) = 0.2.
    m = np.array([[1, 0, 1], [0, 0, 0], [0, 1, 1]])
    assert cohen_kappa(m) == pytest.approx(0.2)
    assert cohen_kappa(np.diag([3, 1, 4])) == pytest.approx(1.0)
    # Always disagreeing in a balanced way is worse than chance: p_o = 0, p_e = 0.5, κ = −1.
    assert cohen_kappa(np.array([[0, 2], [2, 0]])) == pytest.approx(-1.0)


def test_cohen_kappa_undefined_cases():
    assert cohen_kappa(np.zeros((3, 3))) is None
    assert observed_agreement(np.zeros((3, 3))) is None
    assert cohen_kappa(np.array([[0, 0, 0], [0, 0, 0], [0, 0, 5]])) is None  # both always 'none': p_e = 1
    with pytest.raises(ValueError, match=r"square, got shape \(2, 3\)"):
        cohen_kappa(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="counts ≥ 0"):
        cohen_kappa(np.array([[1, -1], [0, 1]]))


def test_fleiss_kappa_textbook_example():
    # Fleiss' worked example as in Wikipedia's article: 10 items, 14 raters, 5 categories; κ ≈ 0.210.
    counts = np.array(
        [
            [0, 0, 0, 0, 14],
            [0, 2, 6, 4, 2],
            [0, 0, 3, 5, 6],
            [0, 3, 9, 2, 0],
            [2, 2, 8, 1, 1],
            [7, 7, 0, 0, 0],
            [3, 2, 6, 3, 0],
            [2, 5, 3, 2, 2],
            [6, 5, 2, 1, 0],
            [0, 2, 2, 3, 7],
        ]
    )
    assert fleiss_kappa(counts) == pytest.approx(0.20993, abs=5e-5)


def test_fleiss_kappa_small_by_hand():
    # 4 raters, items (3,0,1), (2,1,1), (0,2,2), (1,0,3): P_i = 6/12, 2/12, 4/12, 6/12, mean 0.375;
    # category shares 6/16, 3/16, 7/16: P_e = 94/256; κ = (96 − 94)/(256 − 94) = 1/81.
    counts = np.array([[3, 0, 1], [2, 1, 1], [0, 2, 2], [1, 0, 3]])
    assert fleiss_kappa(counts) == pytest.approx(1 / 81)
    assert fleiss_kappa(np.array([[4, 0], [0, 4]])) == pytest.approx(1.0)
    assert fleiss_kappa(np.zeros((0, 3))) is None
    assert fleiss_kappa(np.array([[3, 0], [3, 0]])) is None  # every rating the same category


def test_fleiss_kappa_errors():
    with pytest.raises(ValueError, match=r"same number of raters, got \[2, 3\]"):
        fleiss_kappa(np.array([[2, 0], [1, 2]]))
    with pytest.raises(ValueError, match="at least 2 raters per item, got 1"):
        fleiss_kappa(np.array([[1, 0], [0, 1]]))


matrices = (
    st.integers(2, 4)
    .flatmap(lambda k: st.lists(st.lists(st.integers(0, 9), min_size=k, max_size=k), min_size=k, max_size=k))
    .map(np.array)
)


@settings(derandomize=True, max_examples=200, deadline=None)
@given(matrices, st.randoms(use_true_random=False))
def test_cohen_kappa_properties(m, rnd):
    kappa = cohen_kappa(m)
    if kappa is None:
        return
    assert -1.0 - 1e-12 <= kappa <= 1.0 + 1e-12
    assert cohen_kappa(m.T) == pytest.approx(kappa)  # which judge is which does not matter
    order = list(range(len(m)))
    rnd.shuffle(order)
    assert cohen_kappa(m[np.ix_(order, order)]) == pytest.approx(kappa)  # nor the order of labels
    # Agreement beyond chance has the sign of p_o − p_e.
    n = m.sum()
    p_e = float(m.sum(axis=1) @ m.sum(axis=0)) / n**2
    assert np.sign(round(kappa, 12)) == np.sign(round(np.trace(m) / n - p_e, 12))
