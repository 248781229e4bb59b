"""The search's row grouping (planning/cells.py) gives exactly np.unique's answers."""

from __future__ import annotations

import numpy as np
import pytest

from tspfl_drake.dynamics import groups
from tspfl_drake.planning import cells


def _partition(lab: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(np.flatnonzero(lab == v)) for v in np.unique(lab)}


def _cases():
    rng = np.random.default_rng(3)
    for n, c, span in ((1, 1, 3), (7, 1, 2), (500, 4, 3), (2000, 10, 2), (300, 2, 10**15)):
        x = rng.integers(-span, span, size=(n, c))
        if n > 10:
            x[n // 2 :] = x[rng.integers(0, n // 2, size=n - n // 2)]  # many duplicates
        yield x
    yield np.zeros((0, 3), dtype=np.int64)
    yield np.array([[np.iinfo(np.int64).min, -1], [np.iinfo(np.int64).max, 0]] * 3)


@pytest.mark.parametrize("spread", [True, False], ids=["hashed", "collisions"])
def test_grouping_equals_numpy_unique(monkeypatch, spread):
    """First occurrences equal np.unique's return_index (sorted) and labels give np.unique's
    partition; with every row sent to one slot of the hash table (all of them colliding) the
    comparison behind the hash gives the same."""
    monkeypatch.setattr(cells, "group_rows", lambda rows: groups.group_rows(rows, spread))
    for x in _cases():
        want = np.sort(np.unique(x, axis=0, return_index=True)[1])
        np.testing.assert_array_equal(cells.first_of_each(x), want)
        inv = np.unique(x, axis=0, return_inverse=True)[1].ravel()
        assert _partition(cells.labels(x)) == _partition(inv)
        label, first, count = groups.group_rows(x, spread)
        assert count == len(want) and np.array_equal(np.flatnonzero(first), want)
        assert np.array_equal(label[want], np.arange(count))  # numbered by first occurrence


def test_first_in_order_equals_numpy_unique():
    """Each cell's first child along a score order, as np.unique's return_index of the cells
    taken in that order, for any integer labels (negative, sparse)."""
    rng = np.random.default_rng(5)
    for n, span in ((1, 1), (50, 3), (3000, 40), (3000, 10**12)):
        cell = rng.integers(-span, span, size=n)
        order = rng.permutation(n)
        want = np.zeros(n, dtype=bool)
        want[np.unique(cell[order], return_index=True)[1]] = True
        np.testing.assert_array_equal(cells.first_in_order(order, cell), want)
    none = np.array([], dtype=np.int64)
    assert cells.first_in_order(none, none).size == 0


def test_grouping_rejects_bad_rows():
    with pytest.raises(ValueError, match="matrix"):
        cells.labels(np.arange(3))
    with pytest.raises(TypeError, match="integers"):
        cells.first_of_each(np.ones((2, 2)))
