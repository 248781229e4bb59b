"""Grouping the search's children by equal rows of integer cells, fast and exactly.

The tree search bins children on grids (duplicates in the state space, cells of the task state)
and needs, per depth, which rows are equal. ``np.unique(rows, axis=0)`` does that by sorting the
rows as opaque byte strings, which took about a quarter of a PAPAA search's wall time. Here each
row is hashed to one 64-bit key, the keys are sorted (a stable sort of integers), and equal
keys are checked to be equal rows; only if two different rows share a key (a hash collision)
does it fall back to ``np.unique``. The results are exactly ``np.unique``'s (a test compares
them, collisions forced included), so the search's plans do not change.
"""

from __future__ import annotations

import numpy as np

# Odd 64-bit multipliers (splitmix64's), one per column cycle; any fixed odd values would do.
_MIX = np.array(
    [0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB, 0xD6E8FEB86659FD93],
    dtype=np.uint64,
)


def _keys(rows: np.ndarray) -> np.ndarray:
    """A 64-bit hash of each row of an int64 matrix (wrapping arithmetic)."""
    u = np.ascontiguousarray(rows, dtype=np.int64).view(np.uint64)
    h = np.zeros(len(u), dtype=np.uint64)
    for k in range(u.shape[1]):
        h = (h ^ u[:, k]) * _MIX[k % len(_MIX)]
        h ^= h >> np.uint64(29)
    return h


def _sorted_groups(rows: np.ndarray):
    """(order, starts): a stable order of the rows by key, and where each group of equal rows
    starts in it; None if two different rows share a key, or ``rows`` is not a non-empty
    matrix (``np.unique`` then answers)."""
    if rows.ndim != 2 or len(rows) == 0:
        return None
    keys = _keys(rows)
    order = np.argsort(keys, kind="stable")
    ks = keys[order]
    same_key = ks[1:] == ks[:-1]
    rs = rows[order]
    if np.any(same_key & np.any(rs[1:] != rs[:-1], axis=1)):
        return None
    starts = np.flatnonzero(np.r_[True, ~same_key])
    return order, starts


def first_of_each(rows: np.ndarray) -> np.ndarray:
    """Indices of each distinct row's first occurrence, ascending: ``np.unique(rows, axis=0,
    return_index=True)[1]`` sorted."""
    rows = np.asarray(rows)
    groups = _sorted_groups(rows)
    if groups is None:
        return np.sort(np.unique(rows, axis=0, return_index=True)[1])
    order, starts = groups
    return np.sort(order[starts])  # a stable sort puts each group's first occurrence first


def labels(rows: np.ndarray) -> np.ndarray:
    """A label per row, equal exactly for equal rows (numbered by first occurrence's key
    order, not lexicographically as ``np.unique``'s inverse: only the partition is the same)."""
    rows = np.asarray(rows)
    groups = _sorted_groups(rows)
    if groups is None:
        return np.unique(rows, axis=0, return_inverse=True)[1].ravel()
    order, starts = groups
    group = np.zeros(len(rows), dtype=np.int64)
    group[starts[1:]] = 1
    out = np.empty(len(rows), dtype=np.int64)
    out[order] = np.cumsum(group)
    return out
