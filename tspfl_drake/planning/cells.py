"""Grouping the search's children by equal rows of integer cells, fast and exactly.

The tree search bins children on grids (duplicates in the state space, cells of the task state)
and needs, per depth, which rows are equal and which child leads each cell in score order.
``np.unique(rows, axis=0)`` answers by sorting the rows as opaque byte strings, which took about
a quarter of a PAPAA search's wall time; a stable sort of row hashes still cost about a tenth.
The compiled grouping of :mod:`~tspfl_drake.dynamics.groups` answers in one pass over the rows
(a hash table whose meeting rows are compared entry by entry). The results are exactly
``np.unique``'s (a test compares them, every hash forced equal included), so the search's plans
do not change.
"""

from __future__ import annotations

import numpy as np

from tspfl_drake.dynamics.groups import group_rows, lead_in_order


def first_of_each(rows: np.ndarray) -> np.ndarray:
    """Indices of each distinct row's first occurrence, ascending: ``np.unique(rows, axis=0,
    return_index=True)[1]`` sorted."""
    _, first, _ = group_rows(_matrix(rows))
    return np.flatnonzero(first)


def labels(rows: np.ndarray) -> np.ndarray:
    """A label per row, equal exactly for equal rows: the groups numbered 0, 1, ... by first
    occurrence (not lexicographically as ``np.unique``'s inverse: only the partition is the
    same)."""
    return group_rows(_matrix(rows))[0]


def first_in_order(order: np.ndarray, label: np.ndarray) -> np.ndarray:
    """Whether each entry of ``order`` (indices into ``label``, integers of any values) is the
    first of its label along ``order``."""
    dense, _, groups = group_rows(_matrix(np.asarray(label).reshape(-1, 1)))
    return lead_in_order(order, dense, groups)


def _matrix(rows) -> np.ndarray:
    rows = np.asarray(rows)
    if rows.ndim != 2:
        raise ValueError(f"rows must be a matrix, got shape {rows.shape}")
    if rows.dtype.kind not in "iu" and len(rows):
        raise TypeError(f"rows must be integers, got {rows.dtype}")
    return rows.astype(np.int64, copy=False)
