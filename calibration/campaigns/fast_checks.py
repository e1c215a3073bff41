"""Checks of a measurement campaign that stay fast for 10^6 poses.

``duplicate_rows`` finds repeated poses with one float sort (rows can only be equal
where their first column ties); ``tall_svd`` takes the SVD of a tall Jacobian
through its R factor (J = Q R: same singular values and right singular vectors).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["duplicate_rows", "tall_svd"]


def duplicate_rows(rows: ArrayLike) -> tuple[int, tuple[int, int] | None]:
    """(number of distinct rows, (first, repeat) 1-based data-row numbers of the
    earliest-repeated row, or None) of an [n x k] array; rows equal as numbers."""
    rows = np.asarray(rows, dtype=float)
    n = rows.shape[0]
    by_first = np.argsort(rows[:, 0], kind="stable")
    first_col = rows[by_first, 0]
    tie = np.zeros(n, dtype=bool)
    tie[1:] = first_col[1:] == first_col[:-1]
    tie[:-1] |= tie[1:]
    candidates = np.sort(by_first[tie])  # rows whose first value is not unique
    if candidates.size == 0:
        return n, None
    sub = rows[candidates]
    order = np.lexsort(sub.T[::-1])  # stable: equal rows stay in file order
    ordered = sub[order]
    same = np.zeros(order.size, dtype=bool)
    same[1:] = np.all(ordered[1:] == ordered[:-1], axis=1)
    repeats = np.flatnonzero(same)
    if repeats.size == 0:
        return n, None
    group_first = order[np.flatnonzero(~same)][np.cumsum(~same) - 1]
    k = repeats[np.argmin(order[repeats])]
    return n - repeats.size, (int(candidates[group_first[k]]) + 1, int(candidates[order[k]]) + 1)


def tall_svd(matrix: ArrayLike) -> tuple[None, np.ndarray, np.ndarray]:
    """numpy.linalg.svd(matrix, full_matrices=False) → (None, s, vt) for an [m x p]
    matrix, through its R factor when m > 4 p (U is not formed)."""
    a = np.asarray(matrix, dtype=float)
    if a.shape[0] > 4 * a.shape[1]:
        a = np.asarray(np.linalg.qr(a, mode="r"))  # mode "r": the R factor alone
    _, s, vt = np.linalg.svd(a, full_matrices=False)
    return None, s, vt
