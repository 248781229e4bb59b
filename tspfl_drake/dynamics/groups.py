"""Compiled grouping of a batch's rows for the tree search (:mod:`~tspfl_drake.planning.cells`).

Every depth of a search asks which of its children have equal rows of integer cells (duplicate
states, cells of the task state) and which child comes first in each cell in score order.
numpy answers with sorts (``np.unique``, or a stable sort of row hashes), several passes over
some ten thousand rows per depth; here one pass over the rows puts each into an open-addressing
hash table, and rows whose hashes meet are compared entry by entry, so the answer is exact
whatever the hash does (tests compare it with ``np.unique``'s, every hash forced equal
included). Groups are numbered by first occurrence.

Self-contained (no callees in other files), so numba's per-file cache check covers it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tspfl_drake.dynamics import threads

#: Compiled as the kernel's entry points are (dynamics/blocks.py ``jit_entry``): cached on
#: disk, IEEE arithmetic, and releasing the GIL.
_jit = njit(cache=True, fastmath=False, error_model="numpy", nogil=True)

# splitmix64's multiplier and a start value (any odd multiplier and any start would do).
_MUL = np.uint64(0x9E3779B97F4A7C15)
_SEED = np.uint64(0x243F6A8885A308D3)
_SHIFT = np.uint64(29)


@_jit
def _group_rows(rows, spread, label, first):
    """Groups of equal rows of an int64 matrix: ``label[i]`` the group of row i (numbered by
    first occurrence), ``first[i]`` whether row i is its group's first; returns the number of
    groups. ``spread`` False sends every row to the same slot (a test of the exact comparison
    behind the hash)."""
    n, m = rows.shape
    size = 2
    while size < 2 * n:
        size *= 2
    mask = np.uint64(size - 1)
    table = np.full(size, -1, dtype=np.int64)
    groups = 0
    for i in range(n):
        h = _SEED
        if spread:
            for c in range(m):
                h = (h ^ np.uint64(rows[i, c])) * _MUL
                h = h ^ (h >> _SHIFT)
        s = h & mask
        while True:
            j = table[s]
            if j < 0:  # a new group
                table[s] = i
                label[i] = groups
                first[i] = True
                groups += 1
                break
            same = True
            for c in range(m):
                if rows[i, c] != rows[j, c]:
                    same = False
                    break
            if same:
                label[i] = label[j]
                first[i] = False
                break
            s = (s + np.uint64(1)) & mask
    return groups


@_jit
def _lead_in_order(order, label, groups, lead):
    """``lead[k]``: whether ``order[k]`` is the first of its group (``label``, numbered
    0..groups-1) along ``order``."""
    seen = np.zeros(groups, dtype=np.bool_)
    for k in range(order.shape[0]):
        g = label[order[k]]
        lead[k] = not seen[g]
        seen[g] = True


def group_rows(rows: np.ndarray, spread: bool = True) -> tuple[np.ndarray, np.ndarray, int]:
    """``(label, first, groups)`` for the rows of an int64 matrix (see :func:`_group_rows`)."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    if rows.ndim != 2:
        raise ValueError(f"rows must be a matrix, got shape {rows.shape}")
    threads.wait_for_compile()  # a compile job started ahead may be compiling these
    label = np.empty(len(rows), dtype=np.int64)
    first = np.empty(len(rows), dtype=np.bool_)
    groups = _group_rows(rows, bool(spread), label, first) if len(rows) else 0
    return label, first, int(groups)


def lead_in_order(order: np.ndarray, label: np.ndarray, groups: int) -> np.ndarray:
    """Whether each entry of ``order`` is the first of its group along ``order``."""
    order = np.ascontiguousarray(order, dtype=np.int64)
    label = np.ascontiguousarray(label, dtype=np.int64)
    threads.wait_for_compile()
    lead = np.empty(len(order), dtype=np.bool_)
    if len(order):
        _lead_in_order(order, label, int(groups), lead)
    return lead


__all__ = ["group_rows", "lead_in_order"]
