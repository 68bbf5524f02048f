"""Agreement between categorical judgements: majority vote, confusion matrix, Cohen's and Fleiss' kappa.

Pure functions on plain sequences and integer arrays. Cohen's kappa (Cohen 1960) compares two
judges of the same items, here the raters' majority and the proposed move:
``κ = (p_o − p_e) / (1 − p_e)`` with ``p_o`` the observed agreement (the confusion matrix's trace over
its total) and ``p_e = Σ_k r_k·c_k / n²`` the agreement expected from the row and column totals alone.
Fleiss' kappa (Fleiss 1971) measures how well many raters agree with each other.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np

__all__ = ["majority", "confusion_matrix", "observed_agreement", "cohen_kappa", "fleiss_kappa"]


def majority(choices: Sequence[str], abstain: str = "none") -> str | None:
    """The choice most of ``choices`` made; ties are broken towards ``abstain``, else None.

    A tie for the most votes that includes ``abstain`` (raters split between moving and not) gives
    ``abstain``: without a majority for a move, not moving is the desired command. A tie between moves
    only (two say up, two say down) has no answer: None, and the item is left out of that axis.

    >>> majority(["in", "in", "none"]), majority(["in", "none"]), majority(["up", "down"])
    ('in', 'none', None)
    """
    if not choices:
        raise ValueError("majority of no choices")
    counts = Counter(choices)
    top = max(counts.values())
    leaders = [c for c, k in counts.items() if k == top]
    if len(leaders) == 1:
        return leaders[0]
    return abstain if abstain in leaders else None


def confusion_matrix(desired: Sequence[str], proposed: Sequence[str], labels: Sequence[str]) -> np.ndarray:
    """``(K, K)`` int64 counts of item pairs: row ``i`` desired ``labels[i]``, column ``j`` proposed
    ``labels[j]``.

    Raises:
        ValueError: the sequences differ in length, or hold a value not in ``labels``.
    """
    if len(desired) != len(proposed):
        raise ValueError(f"{len(desired)} desired and {len(proposed)} proposed values; they must pair up")
    index = {label: k for k, label in enumerate(labels)}
    matrix = np.zeros((len(labels), len(labels)), dtype=np.int64)
    for d, p in zip(desired, proposed, strict=True):
        for value in (d, p):
            if value not in index:
                raise ValueError(f"{value!r} is not one of the labels {list(labels)}")
        matrix[index[d], index[p]] += 1
    return matrix


def _square(matrix: np.ndarray) -> np.ndarray:
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ValueError(f"a confusion matrix is square, got shape {m.shape}")
    if (m < 0).any():
        raise ValueError("a confusion matrix holds counts ≥ 0")
    return m


def observed_agreement(matrix: np.ndarray) -> float | None:
    """``p_o``: the share of items on the diagonal; None for an empty matrix."""
    m = _square(matrix)
    n = m.sum()
    return float(np.trace(m) / n) if n > 0 else None


def cohen_kappa(matrix: np.ndarray) -> float | None:
    """Cohen's kappa of a ``(K, K)`` confusion matrix; None when undefined.

    Undefined (``p_e = 1``) when both judges gave one and the same category to every item, and for an
    empty matrix. 1 is perfect agreement, 0 what chance gives, negative worse than chance.
    """
    m = _square(matrix)
    n = m.sum()
    if n == 0:
        return None
    p_o = np.trace(m) / n
    p_e = float(m.sum(axis=1) @ m.sum(axis=0)) / n**2
    if np.isclose(p_e, 1.0, rtol=0.0, atol=1e-12):
        return None
    return float((p_o - p_e) / (1.0 - p_e))


def fleiss_kappa(counts: np.ndarray) -> float | None:
    """Fleiss' kappa of ``(N, K)`` counts: row ``i`` how many raters put item ``i`` in each category.

    Every item needs the same number of raters ``n ≥ 2``. ``P_i = (Σ_k n_ik² − n) / (n(n − 1))``,
    ``P̄`` their mean, ``P̄_e = Σ_k p_k²`` with ``p_k`` category ``k``'s share of all ratings;
    ``κ = (P̄ − P̄_e) / (1 − P̄_e)``. None when undefined (no items, or every rating in one category).

    Raises:
        ValueError: items with different numbers of raters, or fewer than two.
    """
    c = np.asarray(counts, dtype=np.float64)
    if c.ndim != 2:
        raise ValueError(f"counts must have shape (N, K), got {c.shape}")
    if c.shape[0] == 0:
        return None
    per_item = c.sum(axis=1)
    n = per_item[0]
    if not np.all(per_item == n):
        raise ValueError(
            f"every item needs the same number of raters, got {sorted({int(v) for v in per_item})}"
        )
    if n < 2:
        raise ValueError(f"Fleiss' kappa needs at least 2 raters per item, got {int(n)}")
    p_i = ((c**2).sum(axis=1) - n) / (n * (n - 1))
    p_k = c.sum(axis=0) / c.sum()
    p_e = float((p_k**2).sum())
    if np.isclose(p_e, 1.0, rtol=0.0, atol=1e-12):
        return None
    return float((p_i.mean() - p_e) / (1.0 - p_e))
