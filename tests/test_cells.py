"""The search's row grouping (planning/cells.py) gives exactly np.unique's answers."""

from __future__ import annotations

import numpy as np
import pytest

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


@pytest.mark.parametrize("collide", [False, True], ids=["hashed", "collisions"])
def test_grouping_equals_numpy_unique(monkeypatch, collide):
    """First occurrences equal np.unique's return_index (sorted) and labels give np.unique's
    partition; with every row hashed to one key (collisions) the fallback gives the same."""
    if collide:
        monkeypatch.setattr(cells, "_keys", lambda rows: np.zeros(len(rows), dtype=np.uint64))
    for x in _cases():
        if not collide and len(x):  # the hashed path itself answers, not the fallback
            assert cells._sorted_groups(x) is not None
        want = np.sort(np.unique(x, axis=0, return_index=True)[1])
        np.testing.assert_array_equal(cells.first_of_each(x), want)
        inv = np.unique(x, axis=0, return_inverse=True)[1].ravel()
        assert _partition(cells.labels(x)) == _partition(inv)
