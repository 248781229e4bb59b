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
    bad = ~(np.isfinite(q).all(axis=1) & np.isfinite(v).all(axis=1))
    if bad.any():
        q, v = q.copy(), v.copy()
        q[bad], v[bad] = 0.0, 0.0
        ok = ok & ~bad
    return q, v, ok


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
    n = found.x.shape[1] // 2
    q, v = found.x[:1, :n].copy(), found.x[:1, n:].copy()
    xs = [found.x[0]]
    for u, d in zip(found.u, found.durations):
        steps = max(1, int(np.ceil(config.refine_substeps * d / config.dt - 1e-9)))
        q_prev, v_prev = q, v
        q, v, ok = kernel.integrate(q, v, u[None, :], float(d), steps)
        if not ok[0]:
            return None
        extra = problem.admissible(kernel, q_prev, v_prev, u[None, :], q, v)
        if extra is not None and not extra[0]:
            return None
        xs.append(np.concatenate([q[0], v[0]]))
    goal, _ = problem.assess(kernel, q, v)
    if not goal[0]:
        return None
    x = np.array(xs)
    stats = dict(found.stats)
    stats["refine_max_deviation"] = float(np.max(np.abs(x[:, :n] - found.x[:, :n])))
    return SearchResult(
        success=True, x=x, u=found.u, v=found.v, dt=found.dt, stats=stats, durations=found.durations
    )


def robust(kernel, problem, found: SearchResult, config, stats) -> SearchResult | None:
    """A goal path as the search returns it (torque_mode "hold"): re-integrated accurately
    with ``refine_substeps`` (:func:`refine`), and with ``growth_max`` only if it amplifies a
    state error at most that much (:func:`~tspfl_drake.planning.growth.path_growth`); with
    both off, ``found`` itself. None if either test fails, counted in ``stats``
    (``refine_rejected``, ``growth_rejected`` and the least rejected growth,
    ``growth_rejected_min``); the path's growth is in its stats as ``path_growth``."""
    if config.refine_substeps > 0:
        found = refine(kernel, problem, found, config)
        stats["refine_rejected"] = stats.get("refine_rejected", 0) + (found is None)
    if found is None or config.growth_max <= 0:
        return found
    g = path_growth(kernel, found.x, found.u, found.durations, config.dt)
    if not g <= config.growth_max:
        stats["growth_rejected"] = stats.get("growth_rejected", 0) + 1
        stats["growth_rejected_min"] = min(stats.get("growth_rejected_min", math.inf), g)
        return None
    found.stats = {**found.stats, "path_growth": g}
    return found
