"""Path helpers shared by the tree search and the RRT: diverged rows zeroed, goal tests between
nodes (SearchConfig.goal_substeps) and the accurate re-integration of a found path
(SearchConfig.refine_substeps), checked for its growth of a state error
(SearchConfig.growth_max)."""

from __future__ import annotations

import math

import numpy as np

from tspfl_drake.planning.growth import path_growth
from tspfl_drake.planning.problem import SearchResult


def without_diverged(q, v, ok):
    """Rows whose rollout diverged (NaN/inf; the rollout already flags them) set to 0, so the
    batch evaluations that follow (goal tests, constraints, the next piece), which refuse
    non-finite input, stay finite; the rows stay rejected (``ok`` False)."""
    bad = ~(_finite_rows(q) & _finite_rows(v))
    if bad.any():
        q, v = q.copy(), v.copy()
        q[bad], v[bad] = 0.0, 0.0
        ok = ok & ~bad
    return q, v, ok


def _finite_rows(a) -> np.ndarray:
    """``np.isfinite(a).all(axis=1)``, one column at a time (a reduction over a short last axis
    costs numpy more than the tests themselves)."""
    ok = np.isfinite(a[:, 0])
    for j in range(1, a.shape[1]):
        ok &= np.isfinite(a[:, j])
    return ok


#: Points per interval (both ends included) at which :func:`hermite_samples` interpolates.
HERMITE_SAMPLES = 21


def hermite_samples(p0, m0, p1, m1, h: float, samples: int = HERMITE_SAMPLES) -> np.ndarray:
    """(samples, B): the cubic Hermite interpolant of a quantity with values ``p0``, ``p1`` and
    rates ``m0``, ``m1`` (B,) at the two ends of intervals of ``h`` seconds, at equally spaced
    points from one end to the other. A screen, not a state: the interval's true motion
    differs from it by O(h⁴) times the quantity's fourth derivative."""
    s = np.linspace(0.0, 1.0, samples)[:, None]
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * p0
        + (s3 - 2 * s2 + s) * (h * m0)
        + (3 * s2 - 2 * s3) * p1
        + (s3 - s2) * (h * m1)
    )


def goal_between_nodes(kernel, problem, config, parents, level, near_mask):
    """Children near the goal re-integrated in ``goal_substeps`` pieces; goal hits inside Δt.

    Returns ``(level, last_duration)`` pairs in child order: a one-entry tree level holding the
    child's state at the hit, and the shortened length of its interval.
    """
    if near_mask is None:
        return []
    near = np.flatnonzero(near_mask)
    if len(near) == 0:
        return []
    G = config.goal_substeps
    sub = max(1, -(-config.substeps // G))
    par = level["parent"][near]
    q, v = parents["q"][par], parents["v"][par]
    u = level["u"][near]
    hit_at = np.full(len(near), -1)
    hq, hv = np.zeros_like(q), np.zeros_like(v)
    alive = np.ones(len(near), dtype=bool)
    q_prev, v_prev = q, v
    for g in range(G):
        q, v, ok = without_diverged(*kernel.integrate(q, v, u, config.dt / G, sub))
        alive &= ok
        extra = problem.admissible(kernel, q_prev, v_prev, u, q, v)
        if extra is not None:
            alive &= extra
        q_prev, v_prev = q, v
        goal, _ = problem.assess(kernel, q, v)
        new = alive & (hit_at < 0) & goal
        hit_at[new], hq[new], hv[new] = g, q[new], v[new]
    out = []
    for i in np.flatnonzero(hit_at >= 0):
        c = near[i]
        one = dict(
            parent=level["parent"][c : c + 1],
            action=level["action"][c : c + 1],
            u=level["u"][c : c + 1],
            q=hq[i : i + 1],
            v=hv[i : i + 1],
        )
        out.append((one, (hit_at[i] + 1) * config.dt / G))
    return out


def refine(kernel, problem, found: SearchResult, config) -> SearchResult | None:
    """Re-integrates a found path's torques accurately (see SearchConfig.refine_substeps)."""
    return refine_all(kernel, problem, [found], config)[0]


def refine_all(kernel, problem, founds: list, config) -> list:
    """:func:`refine` of every path of ``founds`` (paths of one depth: the same number of
    intervals), integrated together, one kernel call per interval (and duration) for the paths
    still within their limits: each path gets the numbers it gets alone, since the kernel
    integrates its rows independently."""
    if not founds:
        return []
    m = len(founds[0].u)
    if any(len(f.u) != m for f in founds):
        return [refine_all(kernel, problem, [f], config)[0] for f in founds]
    n = founds[0].x.shape[1] // 2
    x0 = np.array([f.x[0] for f in founds])
    q, v = x0[:, :n].copy(), x0[:, n:].copy()
    U = np.array([f.u for f in founds])
    D = np.array([f.durations for f in founds], dtype=float)
    alive = np.ones(len(founds), dtype=bool)
    xs = [x0]
    for i in range(m):
        q_next, v_next = q.copy(), v.copy()  # a row already out stays where it left
        ok = alive.copy()
        for d in np.unique(D[alive, i]):
            rows = np.flatnonzero(alive & (D[:, i] == d))
            steps = max(1, int(np.ceil(config.refine_substeps * d / config.dt - 1e-9)))
            q_next[rows], v_next[rows], ok[rows] = kernel.integrate(
                q[rows], v[rows], U[rows, i], float(d), steps
            )
        alive &= ok
        # A row that left its limits is out; zeroed, it keeps the batch's checks finite.
        q_next, v_next, alive = without_diverged(q_next, v_next, alive)
        extra = problem.admissible(kernel, q, v, U[:, i], q_next, v_next)
        if extra is not None:
            alive &= extra
        q, v = q_next, v_next
        xs.append(np.hstack([q, v]))
    goal, _ = problem.assess(kernel, q, v)
    alive &= goal
    X = np.stack(xs, axis=1)
    out = []
    for b, found in enumerate(founds):
        if not alive[b]:
            out.append(None)
            continue
        stats = dict(found.stats)
        stats["refine_max_deviation"] = float(np.max(np.abs(X[b, :, :n] - found.x[:, :n])))
        out.append(
            SearchResult(
                success=True,
                x=X[b].copy(),
                u=found.u,
                v=found.v,
                dt=found.dt,
                stats=stats,
                durations=found.durations,
            )
        )
    return out


def robust(kernel, problem, found: SearchResult, config, stats) -> SearchResult | None:
    """A goal path as the search returns it (torque_mode "hold"): re-integrated accurately
    with ``refine_substeps`` (:func:`refine`), and with ``growth_max`` only if it amplifies a
    state error at most that much (:func:`~tspfl_drake.planning.growth.path_growth`); with
    both off, ``found`` itself. None if either test fails, counted in ``stats``
    (``refine_rejected``, ``growth_rejected`` and the least rejected growth,
    ``growth_rejected_min``); the path's growth is in its stats as ``path_growth``."""
    return first_robust(kernel, problem, [found], config, stats)


def first_robust(kernel, problem, founds: list, config, stats) -> SearchResult | None:
    """The first path of ``founds`` that :func:`robust` keeps, with the counts in ``stats``
    that judging them one by one up to it gives. The paths are refined in chunks of 1, 2,
    4, ... (:func:`refine_all`), so the first path costs what it costs alone and a depth whose
    hundreds of goal hits all fail costs a few batched integrations, not hundreds of serial
    ones."""
    start, size = 0, 1
    while start < len(founds):
        chunk = founds[start : start + size]
        start, size = start + len(chunk), min(2 * size, _MAX_CHUNK)
        refined = (
            refine_all(kernel, problem, chunk, config) if config.refine_substeps > 0 else chunk
        )
        for found in refined:
            if config.refine_substeps > 0:
                stats["refine_rejected"] = stats.get("refine_rejected", 0) + (found is None)
            if found is None:
                continue
            if config.growth_max <= 0:
                return found
            g = path_growth(kernel, found.x, found.u, found.durations, config.dt)
            if g <= config.growth_max:
                found.stats = {**found.stats, "path_growth": g}
                return found
            stats["growth_rejected"] = stats.get("growth_rejected", 0) + 1
            stats["growth_rejected_min"] = min(stats.get("growth_rejected_min", math.inf), g)
    return None


#: The largest chunk :func:`first_robust` refines at once.
_MAX_CHUNK = 256
